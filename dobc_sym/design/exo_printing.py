"""How an exosystem observer (#22) is printed: its keys of ``derive --json`` (new keys only;
the shape's keys keep their meaning, ``p0`` is null: there is no bounded-rate gain) and its rows
of the text of ``derive``.  The data is the design's (:mod:`.exo_gain`); the layout is
:mod:`.printing`'s."""
from __future__ import annotations

from typing import Any

import sympy as sp



def expressions(d) -> dict:
    """The exosystem observer's printed expressions: p and ż as lists (S entries), l as rows
    (S×n), ξ̂ = z + p, and the error matrix A − K D(x) C (over the parameters and states)."""
    from .exosystem import error_matrix     # deferred: numpy (an exosystem design only)
    g = d.gain
    D = sp.ImmutableMatrix(d.D)
    xi = [z + p for z, p in zip(d.gain.symbols(len(d.chains))[1], d.estimator.p)]
    M = error_matrix(g.exo, g.K, D)
    return {"p": list(d.estimator.p), "l": _rows(d.l), "observer": d.observer, "xi_hat": xi,
            "error_matrix": _rows(M)}


def _rows(m) -> list:
    return [list(m.row(i)) for i in range(m.rows)]


def _numbers(m) -> list:
    return [[_num(v) for v in row] for row in _rows(sp.Matrix(m))]


def _num(v) -> float | int:
    """A number of the design (a sympy number or a Python one) for the JSON."""
    return int(v) if isinstance(v, int) or getattr(v, "is_Integer", False) else float(v)


def _model(model) -> dict:
    """One disturbance model as the JSON shows it (the model file's table)."""
    out: dict[str, Any] = {"kind": model.kind}
    if model.kind == "polynomial":
        out["order"] = model.order
    elif model.kind == "harmonic":
        out.update(frequencies=[_num(w) for w in model.frequencies], constant=model.constant)
    elif model.kind == "exosystem":
        out.update(A=[[sp.sstr(e) for e in row] for row in _rows(model.A)],
                   C=[[sp.sstr(e) for e in row] for row in _rows(model.C)])
    return out


def json_keys(d, exprs: dict) -> dict:
    """The new keys of an exosystem design's JSON (module docstring)."""
    g = d.gain
    names = [w.name for w in d.system.disturbances]
    models = [_model(m) for m in g.exo.models]
    response = None if g.response is None else [
        {**row, "disturbance": names[row["disturbance"]]} for row in g.response]
    return {
        "disturbance_model": models[0] if g.scalar else dict(zip(names, models)),
        "exosystem": {"A": _numbers(g.exo.A), "C": _numbers(g.exo.C), "size": g.exo.size},
        "K": _numbers(g.K),
        "K_source": g.K_source,
        "nominal_D": _numbers(g.nominal),
        "lambda0": float(g.lambda0),
        "lambda0_method": g.lambda0_method,
        "lyapunov_P": _numbers(g.certificate.P),
        "sqrt_kappa": g.certificate.sqrt_kappa,
        "observer_poles": None if g.poles is None else [
            [float(sp.re(p)), float(sp.im(p))] for p in g.poles],
        "frequency_response": response,
        "xi_hat": exprs["xi_hat"],
        "error_matrix": exprs["error_matrix"],
        "sampled_step_limits": step_limits(d),
    }


def step_limits(d) -> dict:
    """Each discretization's certified stability region (#22 item 4): ``dt_max`` the largest
    certified sample period (null: every dt) and ``why`` what the certificate is.  The key
    ``max_euler_step`` keeps its meaning (forward Euler on the error dynamics at constant n),
    which is not the ``euler`` update of an exosystem observer (e^{A dt} kept exact)."""
    from .discrete import DISCRETIZATIONS       # deferred: the registry imports the design
    from .exo_discrete import step_limit
    out = {}
    for name in sorted(DISCRETIZATIONS):
        limit, why = step_limit(d, DISCRETIZATIONS[name])
        out[name] = {"dt_max": None if limit is None else float(limit), "why": why}
    return out


def describe(model) -> str:
    if model.kind == "harmonic":
        modes = ", ".join(f"{float(w):g}" for w in model.frequencies)
        return (f"harmonic at {modes} rad/s"
                + (" and a constant" if model.constant else ", no constant mode"))
    if model.kind == "polynomial":
        return f"polynomial of order {model.order} (w^({model.order}) = 0)"
    if model.kind == "exosystem":
        return "exosystem (A, C given)"
    return "bounded rate (A = 0, C = 1)"


def text_rows(d, data: dict) -> list:
    """The rows of the exosystem observer in ``derive``'s text (after the output chain)."""
    g = d.gain
    names = [w.name for w in d.system.disturbances]
    rows = [(f"disturbance model of {w}", describe(m)) for w, m in zip(names, g.exo.models)]
    rows += [(f"exosystem A row {i + 1}", ", ".join(map(str, r)))
             for i, r in enumerate(data["exosystem"]["A"])]
    rows += [(f"exosystem C row {i + 1}", ", ".join(map(str, r)))
             for i, r in enumerate(data["exosystem"]["C"])]
    rows += [(f"K row {i + 1}", ", ".join(map(str, r))) for i, r in enumerate(data["K"])]
    rows += [("K", data["K_source"])]
    if g.poles is not None:
        rows += [("poles of A - K D C", ", ".join(f"{complex(a, b):.6g}"
                                                  for a, b in data["observer_poles"]))]
    rows += [("lambda0 (P: (A-KDC)'P + P(A-KDC) <= -2 lambda0 P)",
              f"{data['lambda0']:.6g}  ({data['lambda0_method']})"),
             ("sqrt(kappa(P))", f"{data['sqrt_kappa']:.6g}")]
    rows += [(f"sampled {name} stable for dt", "every dt" if lim["dt_max"] is None else
              f"< {lim['dt_max']:.6g}" if lim["dt_max"] > 0 else "not certified")
             for name, lim in data["sampled_step_limits"].items()]
    rows += [(f"p_{i + 1} = (K phi)_{i + 1}", e) for i, e in enumerate(data["p"])]
    rows += [(f"l row {i + 1} = dp_{i + 1}/dx", ", ".join(r)) for i, r in enumerate(data["l"])]
    rows += [(f"xi_hat_{i + 1} = z_{i + 1} + p_{i + 1}", e)
             for i, e in enumerate(data["xi_hat"])]
    z_dot = data["observer"]["z_dot"]
    rows += [(f"z_dot_{i + 1}", e) for i, e in enumerate(z_dot)]
    w_hat = data["observer"]["w_hat"]
    rows += ([("w_hat = C xi_hat", w_hat)] if isinstance(w_hat, str) else
             [(f"w_hat_{k + 1} = (C xi_hat)_{k + 1}", e) for k, e in enumerate(w_hat)])
    for row in data["frequency_response"] or ():
        text = f"{row['residual']:.3g}"
        if "residual_low" in row:
            text += (f"; {row['residual_low']:.3g} and {row['residual_high']:.3g} at "
                     f"{100 * row['frequency_error']:g} % below and above")
        rows += [(f"|S(j{row['frequency']:g})| ({row['disturbance']}: residual fraction)",
                  text)]
    return rows


__all__ = ["describe", "expressions", "json_keys", "text_rows"]
