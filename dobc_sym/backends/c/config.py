"""The options of the C target (:class:`~dobc_sym.backends.options.CConfig`, defined with
every backend's options)."""
from __future__ import annotations

from ..options import CConfig

__all__ = ["CConfig"]
