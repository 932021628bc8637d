"""A design's signals as vectors: the scalar design is the 1×1 case of the vector one (#14).

:func:`signals` reads a :class:`~.derivation.Derivation` of either shape as the same shapes: m inputs, q disturbances, q observer states, q estimates and q outputs, the
columns of g1 (n×m) and g2 (n×q), ż, ŵ and the control law as tuples.  The code generators,
the simulation and the python-control export read it, so that one code path serves both and a
scalar model builds exactly the expressions it built before.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp


@dataclass(frozen=True)
class Signals:
    vector: bool              # a vector model (m > 1 or q > 1)
    inputs: tuple             # u_1..u_m (symbols)
    disturbances: tuple       # w_1..w_q (symbols)
    z: tuple                  # the observer's states z_1..z_q (symbols)
    w_hat_symbols: tuple      # ŵ in the control law (symbols)
    z_dot: tuple              # ż (q expressions)
    w_hat: tuple              # ŵ = z + p (q expressions)
    control: tuple | None     # u = α + β·ŵ (m expressions), None without a controller
    alpha: tuple | None       # the baseline α (m expressions)
    g1: tuple                 # its m columns, each n expressions
    g2: tuple                 # its q columns
    h: tuple                  # the q outputs
    p: tuple = ()             # p(x) = P0 φ (q), or K φ of an exosystem observer (#22: S)

    @property
    def m(self) -> int:
        return len(self.inputs)

    @property
    def q(self) -> int:
        return len(self.disturbances)

    @property
    def nz(self) -> int:
        """The observer's states: q, or S for an exosystem observer (#22)."""
        return len(self.z)

    def estimate_names(self) -> list[str]:
        """The estimates' names: ``w_hat`` for a scalar model, ``d1_hat``, ... (after each
        disturbance) for a vector one."""
        if not self.vector:
            return ["w_hat"]
        return self.named_estimates()

    def named_estimates(self) -> list[str]:
        """The estimates under the model's names, each disturbance's + ``_hat`` (``F_hat`` for
        a scalar disturbance ``F``; ``w_hat`` for one named ``w``): the name every output that
        names signals gives them (#20 item 12), beside a scalar's legacy ``w_hat``."""
        return [f"{w.name}_hat" for w in self.disturbances]


def _columns(matrix) -> tuple:
    """The columns of g1 or g2 (a scalar model's vector is its one column)."""
    matrix = sp.Matrix(matrix)
    return tuple(tuple(matrix[:, k]) for k in range(matrix.cols))


def _tuple(value) -> tuple | None:
    if value is None:
        return None
    if isinstance(value, sp.MatrixBase):
        return tuple(value)
    return tuple(value) if isinstance(value, (tuple, list)) else (value,)


def signals(design) -> Signals:
    """The design's signals as vectors (the module docstring)."""
    sys_, (_, z, w_hat_symbols) = design.system, design.internals
    inputs, disturbances = tuple(sys_.inputs), tuple(sys_.disturbances)
    return Signals(
        vector=not design.gain.scalar, inputs=inputs, disturbances=disturbances,
        z=z, w_hat_symbols=w_hat_symbols, z_dot=design.estimator.z_dot,
        w_hat=design.estimator.w_hat, control=_tuple(design.control), alpha=_tuple(design.alpha),
        g1=_columns(sys_.g1), g2=_columns(sys_.g2),
        h=sys_.outputs, p=design.estimator.p)


__all__ = ["Signals", "signals"]
