"""Robustness against the true plant (#23 item 5): ``dobc-sym robust`` and
:func:`robust`.

The model's uncertain parameters (``{ value, range }`` in [parameters]) span a box; the
design keeps the nominal values.  :func:`robust` gives

- the local certificate (:mod:`.local`): the closed loop linearised at an operating point,
  Hurwitz for every parameter of the box (interval Routh–Hurwitz), or refuted with a witness —
  always labelled "local (linearised)";
- the sampled analysis (:mod:`.sampled`): the box's corners and seeded Latin-hypercube points,
  each a closed-loop run of the scenario with that true plant;
- when asked, the smallest robust observer gain (:mod:`.gain`).
"""
from __future__ import annotations

#: the public names, imported on first use (PEP 562): ``dobc_sym.robustness.command`` is read
#: by every command's parser, and numpy and the simulators load only when an analysis runs
_LAZY = {name: "dobc_sym.robustness.analysis" for name in
         ("LABEL", "RobustResult", "certificate", "robust", "summary_text", "uncertain_box")}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'dobc_sym.robustness' has no attribute {name!r}")


__all__ = sorted(_LAZY)
