"""The derivation: every quantity of the Chen-Guo design as sympy objects, computed once.

:func:`derive` is the only place that does symbolic work; backends read a :class:`Derivation`
and never derive again.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import sympy as sp

from .control import (closed_loop_coefficients, composite_law, disturbance_gain,
                      feedback_linearization, input_relative_degree, matching, zero_dynamics)
from ..symbolic.certify import check_denominators
from ..budget import limited, scope
from ..symbolic.graph import Graph, distinct_ops, finish
from ..model.system import ControlAffineSystem
from .observer import (P0, W_HAT, Z, OutputChain, choose_p0, disturbance_relative_degree,
                       n_bounds, observer)

#: JSON and text print an expression in full up to this many operations (as a tree); beyond it
#: the printed quantities share common subexpressions ``_s1, _s2, ...``
PRINT_LIMIT = 20_000


@dataclass(frozen=True, eq=False)
class Derivation:
    """The paper's design for one system.  Attribute names follow the JSON keys."""

    system: ControlAffineSystem
    relative_degree: int                 # ρ (Assumption 1)
    lie_derivatives: tuple               # L_f^k h for k = 0..ρ−1
    output_derivative: sp.Expr           # L_f^(ρ−1) h
    n: sp.Expr                           # L_g2 L_f^(ρ−1) h
    n0: sp.Expr                          # min |n(x)|
    n_sign: int                          # sign of n (Remark 2: the sign p0 must have)
    n0_method: str                       # how n0 was established
    n_max: sp.Expr                       # max |n(x)|: the observer's fastest rate is |p0|·n_max
    n0_certified: bool
    p: sp.Expr                           # eq. (6), in terms of the symbol p0
    l: tuple                             # eq. (5), one entry per state
    p0: sp.Expr                          # the gain's value
    p0_source: str
    z_dot: sp.Expr                       # eq. (3)
    drift_derivative: sp.Expr            # L_(f + g1 u) L_f^(rho-1) h: z_dot = -p0 n (z + p) - p0 ·this
    w_hat: sp.Expr                       # eq. (3)
    matched: bool                        # eq. (11) has a solution
    matching_reason: str
    g0: sp.Expr | None
    beta: sp.Expr | None                 # −g0 (Theorem 3), or the mismatched gain
    beta_kind: str                       # "matched", "mismatched" or "none"
    beta_reason: str
    alpha: sp.Expr | None
    control: sp.Expr | None              # eq. (8)
    disturbance_rate: sp.Expr | None     # wd of eq. (2)
    estimation_error_bound: sp.Expr | None   # |wd/(p0 n0)|, eq. (7)
    input_relative_degree: int | None    # r, from u to h
    input_gain: sp.Expr | None           # L_g1 L_f^(r−1) h
    input_gain_certified: bool
    coefficients: tuple | None           # c0..c(r−1) of a feedback-linearising baseline
    zero_dynamics: dict | None           # linearised at the equilibrium, when r < n
    warnings: tuple
    p0_symbol: sp.Symbol = field(default=P0)
    z_symbol: sp.Symbol = field(default=Z)
    w_hat_symbol: sp.Symbol = field(default=W_HAT)

    @property
    def observer(self) -> dict:
        """{"z_dot": ż, "w_hat": ŵ} of eq. (3)."""
        return {"z_dot": self.z_dot, "w_hat": self.w_hat}

    @property
    def max_euler_step(self) -> sp.Expr:
        """2/(|p0|·n_max): forward Euler on (3) is stable only for dt below this."""
        return 2 / (abs(self.p0) * self.n_max)

    @property
    def name(self) -> str:
        return self.system.name

    @property
    def param_symbols(self) -> tuple:
        """The parameter vector's symbols: the model's [parameters] in file order, then p0."""
        return (*self.system.parameters, self.p0_symbol)

    def default_params(self) -> list[float]:
        """The parameter vector with the model's values (and the derived p0)."""
        return [float(v) for v in self.system.parameters.values()] + [float(self.p0)]

    # ------------------------------------------------------------------ output
    def expressions(self) -> dict[str, Any]:
        """The printed symbolic quantities, by JSON key (None where absent)."""
        return {
            "output_derivative": self.output_derivative, "n": self.n, "p": self.p,
            "l": list(self.l), "observer": {"z_dot": self.z_dot, "w_hat": self.w_hat},
            "g0": self.g0, "beta": self.beta, "alpha": self.alpha, "control": self.control,
            "input_gain": self.input_gain,
            "coefficients": None if self.coefficients is None else list(self.coefficients),
        }

    def to_dict(self) -> dict[str, Any]:
        """What ``dobc-sym derive --json`` prints."""
        exprs, subexpressions = _printable(self.expressions())
        sys_ = self.system
        out: dict[str, Any] = {
            "name": sys_.name,
            "states": [s.name for s in sys_.states],
            "input": sys_.input.name,
            "disturbance": sys_.disturbance.name,
            "parameters": {s.name: _num(v) for s, v in sys_.parameters.items()},
            "references": [r.name for r in sys_.references],
            "relative_degree": self.relative_degree,
            "output_derivative": exprs["output_derivative"],
            "n": exprs["n"],
            "n0": _num(self.n0),
            "n_sign": self.n_sign,
            "n0_method": self.n0_method,
            "n_max": _num(self.n_max),
            "n0_certified": self.n0_certified,
            "max_euler_step": _num(self.max_euler_step),
            "p": exprs["p"],
            "l": exprs["l"],
            "p0": _num(self.p0),
            "p0_source": self.p0_source,
            "observer": exprs["observer"],
            "matched": self.matched,
            "input_relative_degree": self.input_relative_degree,
            "input_gain": exprs["input_gain"],
            "input_gain_certified": self.input_gain_certified,
            "beta_kind": self.beta_kind,
            "controller_kind": sys_.controller_kind,
            "coefficients": exprs["coefficients"],
            "zero_dynamics": self.zero_dynamics,
            "warnings": list(self.warnings),
            "g0": exprs["g0"],
            "beta": exprs["beta"],
            "alpha": exprs["alpha"],
            "control": exprs["control"],
            "disturbance_rate": _num(self.disturbance_rate),
            "estimation_error_bound": _num(self.estimation_error_bound),
        }
        if subexpressions:
            out["subexpressions"] = subexpressions
        return out

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    def to_text(self) -> str:
        """A readable derivation, one quantity a line."""
        d = self.to_dict()
        lines = [f"model: {d['name']}  states: {', '.join(d['states'])}  input: {d['input']}  "
                 f"disturbance: {d['disturbance']}"]
        for s in d.get("subexpressions", []):
            lines.append(f"  {s[0]} = {s[1]}")
        rows = [
            ("relative degree rho (w to h)", d["relative_degree"]),
            ("L_f^(rho-1) h", d["output_derivative"]),
            ("n = L_g2 L_f^(rho-1) h", d["n"]),
            ("n0 = min |n|", f"{d['n0']}  ({d['n0_method']})"),
            ("p0", f"{d['p0']}  ({d['p0_source']})"),
            ("p = p0 L_f^(rho-1) h  (6)", d["p"]),
        ]
        rows += [(f"l[{i}] = dp/d{s}  (5)", e) for i, (s, e) in enumerate(zip(d["states"], d["l"]))]
        rows += [
            ("z_dot  (3)", d["observer"]["z_dot"]),
            ("w_hat  (3)", d["observer"]["w_hat"]),
            ("matched  (11)", f"{d['matched']}  ({self.matching_reason})"),
        ]
        if d["input_relative_degree"] is not None:
            rows += [("relative degree r (u to h)", d["input_relative_degree"]),
                     ("L_g1 L_f^(r-1) h", d["input_gain"])]
        if d["zero_dynamics"] is not None:
            zd = d["zero_dynamics"]
            rows += [("zero dynamics", ", ".join(f"{complex(a, b):.4g}" for a, b in zd["eigenvalues"])
                      if zd["computed"] else zd["reason"])]
        if d["matched"]:
            rows += [("g0", d["g0"]), ("beta = -g0  (Theorem 3)", d["beta"])]
        elif d["beta"] is not None:
            rows += [(f"beta ({d['beta_kind']})", f"{d['beta']}  ({self.beta_reason})")]
        if d["coefficients"] is not None:
            rows += [("closed loop s^r + ... coefficients c0..", ", ".join(d["coefficients"]))]
        if d["alpha"] is not None:
            rows += [("alpha (baseline)", d["alpha"]), ("u = alpha + beta w_hat  (8)", d["control"])]
        if d["estimation_error_bound"] is not None:
            rows += [("|w - w_hat| bound wd/(p0 n0)  (7)", d["estimation_error_bound"])]
        width = max(len(k) for k, _ in rows)
        lines += [f"{k.ljust(width)} : {v}" for k, v in rows]
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines) + "\n"


def _num(v) -> float | int | None:
    if v is None:
        return None
    if isinstance(v, (int, float)):
        return v
    if v.is_Integer:
        return int(v)
    return float(v)


def _flatten(tree: Any, out: list) -> None:
    if isinstance(tree, dict):
        for v in tree.values():
            _flatten(v, out)
    elif isinstance(tree, list):
        for v in tree:
            _flatten(v, out)
    elif tree is not None:
        out.append(tree)


def _rebuild(tree: Any, values: list) -> Any:
    if isinstance(tree, dict):
        return {k: _rebuild(v, values) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_rebuild(v, values) for v in tree]
    if tree is None:
        return None
    return values.pop(0)


def _printable(tree: dict) -> tuple[dict, list]:
    """Strings for every expression; common subexpressions when any of them is large."""
    flat: list = []
    _flatten(tree, flat)
    graph = Graph()
    if max((graph.tree_ops(e) for e in flat), default=0) <= PRINT_LIMIT:
        return _rebuild(tree, [sp.sstr(e) for e in flat]), []
    symbols = sp.numbered_symbols("_s", start=1)
    replacements, reduced = sp.cse(flat, symbols=symbols, optimizations=None, order="none")
    subs = [[str(s), sp.sstr(e)] for s, e in replacements]
    return _rebuild(tree, [sp.sstr(e) for e in reduced]), subs


def _model_fields(system: ControlAffineSystem) -> dict[str, sp.Expr]:
    fields = {}
    for key in ("f", "g1", "g2"):
        for i, e in enumerate(getattr(system, key)):
            fields[f"dynamics.{key}[{i}] = {e}"] = e
    fields[f"dynamics.h = {system.h}"] = system.h
    if system.alpha is not None:
        fields["controller.alpha"] = system.alpha
    return fields


def _simplest(e: sp.Expr, graph: Graph) -> sp.Expr:
    """``e`` simplified when it is small enough for sympy's simplify and that makes it shorter
    (simplify costs a noticeable fraction of a second: only where it can decide something)."""
    if graph.tree_ops(e) > 400:
        return e
    with limited("simplifying n(x)"):
        s = sp.simplify(e)
    return s if sp.count_ops(s) < sp.count_ops(e) else e


def derive(system: ControlAffineSystem, *, time_budget: float = 60.0) -> Derivation:
    """The Chen-Guo design for ``system``: Theorem 1's observer and Theorem 3's composite law.

    ``time_budget`` (seconds) bounds each certification over the domain; past it the
    derivation stops with a DerivationError instead of running on.
    """
    with scope(time_budget):
        return _derive(system, time_budget)


def _derive(system: ControlAffineSystem, time_budget: float) -> Derivation:
    graph = Graph()
    check_denominators(system, _model_fields(system), seconds=time_budget)
    chain = OutputChain(system, graph)
    rd = disturbance_relative_degree(system, graph, chain)
    lie_derivatives = tuple(finish(e, graph) for e in rd.lie_derivatives)
    phi = lie_derivatives[-1]
    n = finish(rd.n, graph)
    if graph.symbols(n) & set(system.states):
        n = _simplest(n, graph)  # n may be constant in disguise (sin**2 + cos**2)
    nb = n_bounds(system, n, graph, seconds=time_budget)
    n0, sign = nb.n0, nb.sign
    p0, p0_source = choose_p0(system, n0, sign)
    obs = observer(system, phi, n, graph)
    match = matching(system, graph)
    fl = system.controller_kind == "feedback_linearization"
    inp = input_relative_degree(system, graph, chain, required=fl, seconds=time_budget)
    coeffs = alpha = None
    if fl:
        coeffs = closed_loop_coefficients(system, inp.r)
        alpha = feedback_linearization(system, chain, inp.gain, coeffs, graph)
    elif system.alpha is not None:
        alpha = system.alpha
    beta, beta_kind, beta_reason = disturbance_gain(system, chain, rd.rho, inp.r, inp.gain,
                                                    coeffs, match, graph)
    control = composite_law(system, match, alpha, beta, beta_kind)
    warnings = []
    zd = None
    if inp.r is not None and inp.r < len(system.states):
        zd = zero_dynamics(system, inp.r)
        if zd["computed"] and not zd["stable"]:
            warnings.append("the zero dynamics are not asymptotically stable at the "
                            "equilibrium: eigenvalues "
                            + ", ".join(f"{complex(a, b):.4g}" for a, b in zd["eigenvalues"])
                            + " are not all in the open left half-plane, and an input-output "
                            "linearising baseline does not act on them")
    if inp.r is not None and not inp.certified:
        warnings.append(inp.note)
    wd = system.disturbance_rate
    bound = None if wd is None else abs(wd / (p0 * n0))
    return Derivation(
        system=system,
        relative_degree=rd.rho,
        lie_derivatives=lie_derivatives,
        output_derivative=phi,
        n=n,
        n0=n0,
        n_sign=sign,
        n0_method=nb.method,
        n_max=nb.n_max,
        n0_certified=nb.certified,
        p=obs.p,
        l=obs.l,
        p0=p0,
        p0_source=p0_source,
        z_dot=obs.z_dot,
        drift_derivative=obs.drift,
        w_hat=obs.w_hat,
        matched=match.matched,
        matching_reason=match.reason,
        g0=match.g0,
        beta=beta,
        beta_kind=beta_kind,
        beta_reason=beta_reason,
        alpha=alpha,
        control=control,
        input_relative_degree=inp.r,
        input_gain=inp.gain,
        input_gain_certified=inp.certified,
        coefficients=coeffs,
        zero_dynamics=zd,
        warnings=tuple(warnings),
        disturbance_rate=wd,
        estimation_error_bound=bound,
    )


__all__ = ["Derivation", "derive", "distinct_ops"]
