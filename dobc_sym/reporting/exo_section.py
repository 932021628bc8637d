"""The report of an exosystem observer (#22): the shape's document (:mod:`.sections`) with the
observer's section replaced by the exosystem's (its model, A, C, K, the poles, the certificate
P, λ0, √κ(P), p, l, ξ̂, ż, ŵ, the bound and |S(jω)| at the modelled frequencies) and the
sampled-time section with each discretization's certified largest dt; the report's figure gains
the panel of ‖S(jω) e_k‖₂ over frequency (:func:`response_curve`, :func:`draw_response`)."""
from __future__ import annotations

from dataclasses import replace

import sympy as sp

from ..design import exo_printing
from .items import Item, Section

#: the observer's quantities of the design, flattened entry by entry as "exo.KEY.i"
_SHAPED = ("p", "z_dot", "w_hat", "xi_hat")


def _shaped(design) -> dict:
    xi = exo_printing.expressions(design)["xi_hat"]
    return {"p": tuple(design.estimator.p), "z_dot": tuple(design.estimator.z_dot),
            "w_hat": tuple(design.estimator.w_hat), "xi_hat": tuple(xi),
            "l": design.estimator.l}


def exo_shape(base):
    """``base`` (the model's :class:`~.sections.Shape`) for an exosystem observer."""
    def expressions(design) -> dict:
        # a scalar model's p and ż give way to exo.p and exo.z_dot (a vector model's entries
        # stay: they number the σ_k of its report)
        flat = {k: v for k, v in base.expressions(design).items()
                if not (design.gain.scalar and k.split(".")[0] in ("p", "z_dot"))}
        for key, value in _shaped(design).items():
            flat.update({f"exo.{key}.{i}": e for i, e in enumerate(value)})
        return flat

    def rebuild(design, flat: dict) -> dict:
        shaped = _shaped(design)
        ex = base.rebuild(design, {k: v for k, v in flat.items() if not k.startswith("exo.")})
        for key, value in shaped.items():
            entries = [flat[f"exo.{key}.{i}"] for i in range(len(value))]
            shape = value.shape if isinstance(value, sp.MatrixBase) else (len(entries), 1)
            ex[f"exo.{key}"] = sp.ImmutableMatrix(*shape, entries)
        return ex

    sections = list(base.sections)
    sections[2] = _observer
    sections[4] = lambda design, ex: _sampled(design)
    labels = {"estimation_error_bound": "bound ‖C‖·√κ(P)·wd/λ0",
              "estimation_settle_time": "estimation settle time 5/λ0"}
    summary = tuple((k, labels.get(k, label)) for k, label in base.summary
                    if k not in ("scenario_error_bound", "within_estimation_error_bound"))
    caption = base.caption + (" The last panel: the residual fraction |S(jω)| of a sinusoid "
                              "against its frequency (zero at the modelled frequencies).")
    return replace(base, expressions=expressions, rebuild=rebuild, sections=tuple(sections),
                   summary=summary, caption=caption)


def _describe(g, names) -> list:
    items = []
    for w, m in zip(names, g.exo.models):
        items.append(Item(f"disturbance_model.{w}", f"disturbance model of {w}", "#22", None,
                          exo_printing.describe(m)))
    items += [Item("exosystem.A", "A (ξ̇ = A ξ)", "", g.exo.A),
              Item("exosystem.C", "C (w = C ξ)", "", g.exo.C),
              Item("K", "K, the observer gain", "", g.K, g.K_source)]
    if g.poles is not None:
        items.append(Item("observer_poles", "poles of A − K n C", "", None,
                          ", ".join(f"{complex(p):.6g}" for p in g.poles)))
    return items


def _observer(design, ex) -> Section:
    g = design.gain
    names = [w.name for w in design.system.disturbances]
    items = _describe(g, names) + [
        Item("lyapunov_P", "P ≻ 0", "", sp.Matrix(g.certificate.P).evalf(6)),
        Item("lambda0", "λ0: (A − K D C)ᵀP + P(A − K D C) ⪯ −2λ0 P over the domain", "",
             None, f"{float(g.lambda0):.6g} 1/s ({g.lambda0_method})"),
        Item("sqrt_kappa", "√κ(P)", "", None, f"{g.certificate.sqrt_kappa:.6g}"),
        Item("p", "p(x) = K φ(x)", "", ex["exo.p"]),
        Item("l", "l(x) = ∂p/∂x", "", ex["exo.l"]),
        Item("xi_hat", "ξ̂ = z + p", "", ex["exo.xi_hat"]),
        Item("z_dot", "ż = (A − l g2 C) z + A p − l (g2 C p + f + g1 u)", "", ex["exo.z_dot"],
             "l g2 = K D(x): ż = A ξ̂ − K (D(x) C ξ̂ + L_(f+g1 u) φ)"),
        Item("w_hat", "ŵ = C ξ̂", "", ex["exo.w_hat"])]
    bound = design.estimation_error_bound
    items.append(Item("estimation_error_bound", "bound on ‖w − ŵ‖₂: ‖C‖·√κ(P)·sup‖δ‖/λ0", "",
                      bound, "δ = ξ̇ − A ξ (for order r: w^(r)); " +
                      (f"with sup‖δ‖ = wd = {design.disturbance_rate}" if bound is not None
                       else "no disturbance_rate given")))
    for row in g.response or ():
        text = f"{row['residual']:.3g}"
        if "residual_low" in row:
            text += (f"; {row['residual_low']:.3g} and {row['residual_high']:.3g} with the "
                     f"frequency {100 * row['frequency_error']:g} % below and above")
        w = names[row["disturbance"]]
        items.append(Item(f"frequency_response.{w}.{row['frequency']:g}",
                          f"|S(j{row['frequency']:g})| for {w}: the residual fraction", "",
                          None, text))
    return Section("The exosystem disturbance observer", tuple(items),
                   "The disturbance is generated by ξ̇ = A ξ, w = C ξ; the estimation error "
                   "e = ξ − ξ̂ obeys ė = (A − K D(x) C) e (Chen 2004; Li, Yang, Chen & Chen 2014, "
                   "Thm. 3.1). S(s) = 1 − Ŵ/W = det(sI − A)/det(sI − A + nKC) for constant n.")


def _sampled(design) -> Section:
    """Each discretization's certified largest dt (:func:`~..design.exo_discrete.step_limit`)."""
    from ..design.discrete import DISCRETIZATIONS
    from ..design.exo_discrete import step_limit
    items = []
    for method in DISCRETIZATIONS.values():
        limit, why = step_limit(design, method)
        items.append(Item(f"max_step.{method.name}", f"largest dt, {method.title}", "",
                          None if limit is None else sp.Float(limit, 6),
                          ("none: stable for every dt > 0, " if limit is None else "") + why))
    return Section("Sampled-time limits", tuple(items),
                   "The observer run at a sample time dt (the C target and the sampled "
                   "simulation run the same updates).")


def response_curve(design, points: int = 400):
    """(ω, one row per disturbance k of ‖S(jω) e_k‖₂, the modelled frequencies) over a log grid
    from a tenth of the slowest scale (the smallest modelled ω > 0 or pole modulus) to ten times
    the fastest: the residual fraction of a sinusoid of each frequency, zero at the modes; None
    for an exosystem observer whose D depends on the state (no constant-n response)."""
    g = design.exosystem
    if g is None or g.response is None:
        return None
    import numpy as np                  # deferred: the report's figure only
    from ..design.exosystem import sensitivity
    modes = sorted({row["frequency"] for row in g.response if row["frequency"] > 0})
    scales = modes + [abs(complex(p)) for p in g.poles or ()]
    scales = [v for v in scales if v > 0] or [1.0]
    omega = np.logspace(np.log10(min(scales) / 10), np.log10(max(scales) * 10), points)
    rows = np.array([[np.linalg.norm(sensitivity(g.exo, g.K, g.nominal, 1j * w)[:, k])
                      for w in omega] for k in range(g.exo.C.rows)])
    return omega, rows, modes


def draw_response(ax, curve, names) -> None:
    """The residual fraction ‖S(jω) e_k‖₂ of each disturbance against ω (log ω), the modelled
    frequencies marked: where the observer estimates a sinusoid exactly and how fast the
    residual grows off them."""
    omega, rows, modes = curve
    for name, row in zip(names, rows):
        ax.semilogx(omega, row, label=f"{name}: |S(jω)|, the residual fraction of a sinusoid")
    for w in modes:
        ax.axvline(w, color="0.5", ls=":", lw=1.0)
    ax.set_xlabel("frequency ω [rad/s] (dotted: the modelled frequencies)")
    ax.set_ylabel("|S(jω)|")
    ax.set_title("Frequency response of the estimate: S(s) = 1 − Ŵ/W")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize="small")


def notebook_rows(d) -> list:
    """The notebook's rows of an exosystem design: φ, n or D(x), A, C, K, λ0, p and ŵ (the
    display adds the law; the rest is in the report)."""
    column = sp.ImmutableMatrix
    g = d.gain
    rows = [(r"\varphi(x)", "φ = L_f^(ρ−1) h", "eqs. 5, 6",
             column([c.output_derivative for c in d.chains])),
            (r"D(x)", "n(x), or D(x)", "Assumption 1", d.D),
            (r"A", "A (ξ̇ = A ξ)", "exosystem", g.exo.A),
            (r"C", "C (w = C ξ)", "exosystem", g.exo.C),
            (r"K", "K", g.K_source, g.K),
            (r"\lambda_0", "λ0", g.lambda0_method, g.lambda0),
            (r"p(x)", "p(x) = K φ", "", column(list(d.estimator.p))),
            (r"\hat w", "ŵ = C (z + p)", "", column(list(d.estimator.w_hat)))]
    return rows


__all__ = ["exo_shape", "notebook_rows"]
