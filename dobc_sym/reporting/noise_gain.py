"""The price of a faster observer under measurement noise (#24 item 3): the report's runs of the
scenario with the observer's gain scaled by 1/2, 1, 2 and 4, and the noise each leaves on ŵ.

l(x) = ∂p/∂x differentiates the measurement's chain, so the noise reaches ŵ through the gain:
a larger p0 (or P0) tracks the disturbance faster and passes more noise.  Scaling the gain by
k > 0 scales the error's certified rate by k exactly: |k·p0|·n0 for a scalar model, and for a
vector model λ_min(sym(k·P0·D)) = k·λ0 and ‖k·P0·D‖₂ = k·ν, so the scaled design keeps a
certificate that holds.  Each run is the model's own scenario, with the same noise (seed and
standard deviations), measured over its own settled window as the simulation's summary does.
"""
from __future__ import annotations

import dataclasses
import warnings

import sympy as sp

from .items import Item

FACTORS = (0.5, 1.0, 2.0, 4.0)


def scaled(design, k: float):
    """``design`` with its observer gain scaled by ``k`` > 0 (p0 → k·p0; P0 → k·P0 with λ0 and
    ν scaled by k, exactly); None for an exosystem observer, whose gain K is placed, not
    scaled."""
    gain, factor = design.gain, sp.Rational(repr(float(k)))
    if design.exosystem is not None:
        return None
    if gain.scalar:
        new = dataclasses.replace(gain, p0=factor * gain.p0)
    else:
        new = dataclasses.replace(gain, p0=sp.ImmutableMatrix(factor * gain.p0),
                                  lambda0=factor * gain.lambda0, rate_max=factor * gain.rate_max)
    return dataclasses.replace(design, gain=new)


def sweep(design, result) -> tuple | None:
    """(k, the gain's value as text, the certified rate, the standard deviation of the noise on
    each estimate) for each of :data:`FACTORS`; None when the scenario has no noise or the
    gain is not scaled (an exosystem observer)."""
    if result.measurement_noise is None or design.exosystem is not None:
        return None
    from ..sim import simulate      # lazy: numpy and CasADi
    out = []
    for k in FACTORS:
        d = design if k == 1.0 else scaled(design, k)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # the nominal run has said its warnings
            run = result if k == 1.0 else simulate(d, result.scenario)
        std = run.measurement_noise["w_hat_std_with_observer"]
        rate = (abs(d.p0) * d.n0) if d.gain.scalar else d.lambda0
        gain = f"p0 = {float(d.p0):.6g}" if d.gain.scalar else f"{k:g}·P0"
        out.append((k, gain, float(rate), std if isinstance(std, list) else [std]))
    return tuple(out)


def items(points, names) -> list:
    """One report item per scaled gain: its certified rate and the noise on each estimate."""
    def shown(std):
        return ", ".join(f"{n}: {'n/a' if s is None else f'{s:.4g}'}" for n, s in zip(names, std))
    return [Item(f"noise_gain[{i}]", f"std of the noise on the estimate at {gain}", "", None,
                 f"{shown(std)} (certified rate {rate:.4g} 1/s)")
            for i, (_k, gain, rate, std) in enumerate(points)]


def draw(ax, points, names) -> None:
    """The noise on each estimate against the certified rate (log-log): the price of speed."""
    rates = [p[2] for p in points]
    for j, name in enumerate(names):
        values = [p[3][j] for p in points]
        if any(v is None or v <= 0 for v in values):
            continue
        ax.loglog(rates, values, "o-", label=f"{name}: std of the noise on the estimate")
    ax.set_xlabel("certified rate of the estimation error [1/s] (gain × 1/2, 1, 2, 4)")
    ax.set_ylabel("noise std")
    ax.set_title("Measurement noise on the estimate against the observer's speed")
    ax.grid(alpha=0.3, which="both")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize="small")
