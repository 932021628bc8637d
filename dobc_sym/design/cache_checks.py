"""The checks of a loaded design cache (:mod:`.cache`) beyond its schema (issue 20, items 8
and 16): a checksum of the content, the double value of every numeric entry, and what the design
must satisfy whatever its checksum says.  A cache is untrusted data: these keep a hostile one
(1000^(1000^1000), a 3000-level product, ρ = −1, a shortened Lie chain) from running without
bound or generating different code."""
from __future__ import annotations

import hashlib
import json
import math
import sys

import sympy as sp

from ..errors import DerivationError, ModelError


def content_sha256(nodes: list, design: dict) -> str:
    """The SHA-256 of a design's content: its node table and its parts, as compact JSON with
    sorted keys (what a cache's ``design_sha256`` holds).  It tells an edited cache (ρ = −1, a
    shortened Lie chain) from the one dobc-sym wrote; it is a checksum, not a signature: who
    can edit the file can recompute it, and the checks of the loaded design still hold."""
    text = json.dumps({"nodes": nodes, "design": design}, separators=(",", ":"),
                      sort_keys=True, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


NORMAL, LARGEST = sys.float_info.min, sys.float_info.max


def double_value(op: str, node: sp.Expr, values: list[float]) -> float:
    """The value in doubles of a numeric entry from its arguments' values: math on floats, so
    that no exact power of a power is ever computed; a ModelError where it overflows, is not
    real, or underflows from nonzero arguments."""
    try:
        if op == "+":
            return math.fsum(values)
        if op == "**":
            out = math.pow(*values)
        elif op == "*":
            out = math.prod(values)
        else:
            out = complex(node.func(*map(sp.Float, values)))
            out = out.real if out.imag == 0 else math.nan
    except (OverflowError, ValueError, ZeroDivisionError, TypeError):
        out = math.nan
    if not math.isfinite(out) or (out == 0 and all(values)):
        raise ModelError("a constant beyond the range of a double (or not real)")
    return out


def consistent(design) -> None:
    """What a loaded design must satisfy whatever its checksum says: each output's chain starts
    at that output, holds ρ derivatives with 1 ≤ ρ ≤ n, and l has one entry per state."""
    system = design.system
    n = len(system.states)
    for j, (chain, h) in enumerate(zip(design.chains, system.outputs)):
        where = "design.chain" if design.gain.scalar else f"design.chains[{j}]"
        if not 1 <= chain.rho <= n:
            raise DerivationError(f"{where}.rho = {chain.rho} is not between 1 and {n}")
        if len(chain.lie_derivatives) != chain.rho or chain.lie_derivatives[0] != h:
            raise DerivationError(f"{where}.lie_derivatives must be L_f^k h for k = 0.."
                                  f"{chain.rho - 1}, starting at h = {h}")
    rows = len(design.chains) if design.exosystem is None else design.exosystem.exo.size
    if design.l.shape != (rows, n):
        raise DerivationError(f"l must have one entry per state ({n})")
