"""The reference derivatives a feedback-linearising law needs and the model does not list (#24
item 1): never a silent zero.

A law of kind "feedback_linearization" tracks output j with
v_j = y_dj^(r_j) − Σ_(i<r_j) c_ji (L_f^i h_j − y_dj^(i)), α = A(x)⁻¹ (v − b(x)) (a scalar
model: A = L_g1 L_f^(r−1) h).  A derivative y_dj^(i) the model does not list as a reference
(``yd_dot``, ``yd_ddot``, ...) was taken as 0 by the derivation, because the generated code has
no input for it.  The simulation knows y_dj(t) as an expression of t, so it adds what the
missing terms contribute, exactly: Δα = A(x)⁻¹ Δv(t), Δv_j = Σ_(i missing) c_ji y_dj^(i)
(c_j(r_j) = 1), each y_dj^(i) the exact time derivative of the nearest lower reference the
model lists.  A reference whose derivatives are zero (a constant set point) adds nothing.
"""
from __future__ import annotations

import warnings

import casadi as ca
import sympy as sp

from ..model.controller import base_references, derivative_name
from .measure import SimulationWarning
from .scenario import nearest_derivative


class ReferenceDerivativeWarning(SimulationWarning):
    """The simulation differentiated a reference the law needs the derivatives of and the
    model does not list (the generated code takes them as 0)."""


def missing_terms(design, scenario) -> list[tuple]:
    """Per output of a feedback-linearising design, (the reference's name, Δv_j as an
    expression of t and the parameters, the names of the derivatives it supplies); empty when
    no listed law needs a derivative the model lacks, or every such derivative is 0."""
    system = design.system
    if getattr(system, "controller_kind", None) != "feedback_linearization":
        return []
    listed = list(system.references)
    given = dict(zip((r.name for r in listed), scenario.references))
    coeffs, degrees = design.coefficients, design.input_relative_degree
    if not isinstance(degrees, (list, tuple)):          # the scalar model: one output
        coeffs, degrees = (coeffs,), (degrees,)
    out = []
    for base, c, r in zip(base_references(listed), coeffs, degrees):
        c = list(c) + [sp.Integer(1)]
        terms, names = [], []
        for i in range(1, r + 1):
            name = derivative_name(base.name, i)
            if name in given:
                continue
            value = nearest_derivative(base.name, i, given, "simulation.references")
            if value is not None and value != 0:
                terms.append(c[i] * value)
                names.append(name)
        if terms:
            out.append((base.name, sp.Add(*terms), names))
    return out


def feedforward(design, scenario, tt, tx) -> ca.SX | None:
    """Δα = A(x)⁻¹ Δv(t) as SX (a column of m for a vector model), or None when nothing is
    missing.  ``tt`` translates expressions of t and the parameters, ``tx`` those of the
    states and the parameters (the design's values: the controller's side).  Warns once."""
    terms = missing_terms(design, scenario)
    if not terms:
        return None
    warnings.warn("the controller lists no " + "; ".join(
        f"{', '.join(names)} of {base}" for base, _, names in terms) + ": the simulation feeds "
        "the law their exact time derivatives (the generated code takes them as 0; list them "
        "in [controller] references to make them inputs)", ReferenceDerivativeWarning,
        stacklevel=4)
    gain, what = design.input_gain, "A(x)"
    if not isinstance(gain, sp.MatrixBase):   # the scalar model: A = L_g1 L_f^(r−1) h, 1×1
        gain, what = sp.Matrix([[gain]]), "the input gain"
    by_base = {base: dv for base, dv, _ in terms}
    dv = ca.vertcat(*[tt(by_base.get(b.name, sp.Integer(0)), "a reference derivative")
                      for b in base_references(list(design.system.references))[:gain.rows]])
    A = ca.vertcat(*[ca.horzcat(*[tx(gain[i, j], what) for j in range(gain.cols)])
                     for i in range(gain.rows)])
    return ca.solve(A, dv)        # a 1×1 A: Δv / A, the same expression
