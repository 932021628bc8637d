"""Moved to tests/support/fmu_cosim.py (#21 item 8); this name stays importable for one
release (the same objects: ``LIVE`` is the set the callbacks fill)."""
from support.fmu_cosim import *  # noqa: F401,F403
from support.fmu_cosim import LIVE  # noqa: F401
