"""The lumped disturbance (#23 item 4): what the nominal observer estimates on the true plant.

The observer is built from the nominal f̂, ĝ1, ĝ2 (the design's parameter values); the plant it
runs on has the true f, g1, g2, functions of the true values of the uncertain parameters (those
with a ``range``; the others are known).  With ŵ = z + p(x) and l = ∂p/∂x, eq. (3) on the true
plant gives

    ŵ' = ż + l·ẋ = l·ĝ2·(w_eq − ŵ),   w_eq = (l ĝ2)⁻¹ · l · (g2 w + Δf + Δg1 u),

Δf = f − f̂ and Δg1 = g1 − ĝ1.  For a scalar model l = p0·∂φ̂/∂x with φ̂ = L_f̂^(ρ−1) h, so p0
cancels and w_eq = (L_g2 φ̂·w + L_(Δf + Δg1 u) φ̂) / n̂ with n̂ = L_ĝ2 φ̂; a vector model's is the
same with the q×q matrix D̂ = ∂φ̂/∂x·ĝ2 (l ĝ2 = P0·D̂).  The observer's rate stays nominal: the
model error enters as an extra disturbance it estimates, and the composite law compensates it
too — which is why a DOBC is robust, and through u = α + β ŵ it closes a loop, which is where
it may not be (:mod:`dobc_sym.robustness`).

Computed on demand from a design (:func:`lumped_disturbance`), never by ``derive`` itself; a
model without ranges has none, and its outputs are unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .signals import signals

#: an entry above this many operations is shown as computed, not simplified
SIMPLIFY_LIMIT = 300


@dataclass(frozen=True)
class Lumped:
    """w_eq = gain·w + drift + input_gain·u (q entries, each over the states, the inputs, the
    disturbances and the uncertain parameters; the known parameters and p0 are numbers)."""

    uncertain: tuple          # the uncertain parameters' symbols, in file order
    w_eq: tuple               # q expressions
    gain: sp.ImmutableMatrix  # q×q: (l ĝ2)⁻¹ l g2, the identity when g2 is known
    drift: tuple              # q: (l ĝ2)⁻¹ l Δf
    input_gain: sp.ImmutableMatrix   # q×m: (l ĝ2)⁻¹ l Δg1

    def to_dict(self) -> dict:
        """The JSON of ``derive --json``'s ``lumped_disturbance`` key."""
        text = lambda es: [sp.sstr(e) for e in es]  # noqa: E731
        return {"uncertain_parameters": [s.name for s in self.uncertain],
                "w_eq": text(self.w_eq),
                "disturbance_gain": [text(self.gain.row(i)) for i in range(self.gain.rows)],
                "drift_error": text(self.drift),
                "input_gain_error": [text(self.input_gain.row(i))
                                     for i in range(self.input_gain.rows)]}

    def to_text(self) -> str:
        """The lines of ``derive``'s text (after the design's)."""
        names = ", ".join(s.name for s in self.uncertain)
        lines = ["", f"lumped disturbance (the nominal observer on the true plant; {names} "
                     "true, the rest nominal):"]
        many = len(self.w_eq) > 1
        for k, e in enumerate(self.w_eq):
            lines.append(f"  w_eq{f'[{k}]' if many else ''} = {sp.sstr(e)}")
        return "\n".join(lines) + "\n"


def nominal_values(design) -> dict:
    """Every parameter of the design's vector (the model's, then p0 or P0's entries) at its
    nominal value, exactly."""
    system = design.system
    values = dict(system.parameters)
    gains = design.param_symbols[len(values):]
    values.update({s: (v if isinstance(v, sp.Basic) else sp.Float(v)).xreplace(values)
                   for s, v in zip(gains, design.gain.matrix)})
    return values


def _tidy(e: sp.Expr) -> sp.Expr:
    """A small entry simplified (the model error factored out), a large one as computed."""
    if sp.count_ops(e) > SIMPLIFY_LIMIT:
        return e
    return sp.factor(sp.cancel(e))


def _columns(cols: tuple) -> sp.Matrix:
    return sp.Matrix([list(c) for c in cols]).T


def lumped_disturbance(design) -> Lumped | None:
    """The lumped disturbance w_eq of ``design`` on the true plant (module docstring), or None
    when the model gives no parameter ranges."""
    system = design.system
    if not system.parameter_ranges:
        return None
    sig = signals(design)
    nominal = nominal_values(design)
    known = {s: v for s, v in system.parameters.items() if s not in system.parameter_ranges}
    states = list(system.states)
    l = sp.Matrix([[sp.diff(wh, x) for x in states] for wh in sig.w_hat]).xreplace(nominal)
    f = sp.Matrix(list(system.f))
    g1, g2 = _columns(sig.g1), _columns(sig.g2)
    n_hat = l * g2.xreplace(nominal)
    inverse = n_hat.inv() if n_hat.rows > 1 else sp.Matrix([[1 / n_hat[0, 0]]])
    left = inverse * l
    gain = (left * g2.xreplace(known)).applyfunc(_tidy)
    drift = (left * (f.xreplace(known) - f.xreplace(nominal))).applyfunc(_tidy)
    input_gain = (left * (g1.xreplace(known) - g1.xreplace(nominal))).applyfunc(_tidy)
    w, u = sp.Matrix(sig.disturbances), sp.Matrix(sig.inputs)
    w_eq = gain * w + drift + input_gain * u
    return Lumped(tuple(system.parameter_ranges), tuple(w_eq), sp.ImmutableMatrix(gain),
                  tuple(drift), sp.ImmutableMatrix(input_gain))


__all__ = ["Lumped", "lumped_disturbance", "nominal_values"]
