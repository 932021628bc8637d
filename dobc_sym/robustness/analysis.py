"""What :func:`robust` computes and returns (#23 item 5): the local certificate, the sampled
analysis and the gain search of a design over its uncertain parameters' box, and the summary
text (the package's docstring says what each part is)."""
from __future__ import annotations

import csv
import io
import warnings
from dataclasses import dataclass

from ..budget import BudgetExceeded, time_limit
from ..errors import ModelError
from ..model.uncertain import box as parameter_box
from .gain import GainSearch, search
from .local import LABEL, LocalCertificate, certify
from .sampled import SampledAnalysis, analyse


@dataclass(frozen=True)
class RobustResult:
    """What :func:`robust` found (``local`` None when not asked, ``gain`` None likewise)."""

    design: object
    box: dict                    # name -> (lower, upper)
    local: LocalCertificate | None
    sampled: SampledAnalysis
    gain: GainSearch | None
    scenario: object = None
    map_names: tuple = ()        # the two parameters of the figure's map (default the first two)

    def to_dict(self) -> dict:
        """The JSON of ``dobc-sym robust --json``."""
        out = {"model": self.design.name,
               "box": {k: [lo, hi] for k, (lo, hi) in self.box.items()},
               "local": None if self.local is None else self.local.to_dict(),
               "sampled": self.sampled.to_dict()}
        if self.gain is not None:
            out["gain_search"] = self.gain.to_dict()
        return out

    def to_csv(self) -> str:
        """One row per sampled run: its parameters and measures."""
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows(self.sampled.csv_rows())
        return buf.getvalue()

    def figure_png(self) -> bytes:
        from .figure import figure_png      # matplotlib: only when a figure is asked for
        return figure_png(self)

    def figure_file(self, name: str) -> bytes:
        """The figure in the format ``name`` ends with (.png, .svg or .pdf)."""
        from .figure import figure_file
        return figure_file(self, name)


def uncertain_box(design) -> dict:
    """{name: (lower, upper)} of the model's uncertain parameters; an error without any."""
    box = {s.name: b for s, b in parameter_box(design.system).items()}
    if not box:
        raise ModelError("the model gives no parameter ranges: write an uncertain parameter "
                         "as `m = { value = 1.0, range = [0.8, 1.2] }` in [parameters]",
                         source=design.system.source)
    return box


def _warn_unused(design, box: dict) -> None:
    """A range on a parameter the plant's f, g1, g2 do not use changes no run: say so."""
    from ..sim.measure import SimulationWarning
    system = design.system
    used = set().union(*(e.free_symbols for e in (*system.f, *system.g1, *system.g2)))
    for s in system.parameter_ranges:
        if s not in used:
            warnings.warn(f"the range of {s.name} changes nothing: the plant (f, g1, g2) does "
                          "not use it (the design keeps its nominal value)", SimulationWarning,
                          stacklevel=3)


def certificate(design, seconds: float) -> LocalCertificate:
    """The local certificate within ``seconds`` of symbolic work, else "undecided"."""
    try:
        with time_limit(seconds, "the local certificate"):
            return certify(design)
    except BudgetExceeded:
        return LocalCertificate("undecided", f"the symbolic work (the closed loop's "
                                f"linearisation and its conditions) took more than the budget "
                                f"of {seconds:g} s")


def robust(design, scenario=None, *, samples: int = 32, seed: int = 0, local: bool = True,
           max_error: float | None = None, find_gain: bool = False,
           time_budget: float = 60.0, map_names=(), **batch_options) -> RobustResult:
    """The robust analysis of ``design`` over its parameter box (the module docstring).

    ``scenario`` defaults to the model's [simulation] table; ``samples`` Latin-hypercube points
    (seeded by ``seed``) run beside the box's corners; ``find_gain`` with ``max_error`` also
    searches the smallest p0 (or bandwidth) keeping every run's peak output error within it;
    ``map_names`` are the two parameters of the figure's map of the peak error.
    ``batch_options`` go to :func:`dobc_sym.sim.batch.simulate_batch` (settle_time, max_runs,
    max_samples, divergence_factor, progress, ...); ``time_budget`` bounds the certificate's
    symbolic work and each derivation of the gain search.
    """
    box = uncertain_box(design)
    _warn_unused(design, box)
    map_names = _map_names(box, map_names)
    if find_gain and max_error is None:
        raise ModelError("the gain search needs the wanted peak error: give max_error "
                         "(--max-error)")
    cert = certificate(design, time_budget) if local else None
    sampled = analyse(design, box, scenario, samples=samples, seed=seed, **batch_options)
    gain = None
    if find_gain:
        gain = search(design, box, scenario, max_error, samples=samples, seed=seed,
                      time_budget=time_budget, **batch_options)
    return RobustResult(design, box, cert, sampled, gain, scenario, map_names)


def _map_names(box: dict, names) -> tuple:
    """The figure map's two uncertain parameters: ``names`` (checked), else the first two."""
    names = tuple(names)
    if not names:
        return tuple(box)[:2]
    if len(names) != 2 or names[0] == names[1]:
        raise ModelError(f"the map takes two different uncertain parameters, not {names!r}")
    for n in names:
        if n not in box:
            raise ModelError(f"{n!r} is not an uncertain parameter (those with a range: "
                             f"{', '.join(box)})")
    return names


def summary_text(result: RobustResult) -> str:
    """What ``dobc-sym robust`` prints without --json: the box, the verdicts, the witnesses."""
    box = ", ".join(f"{k} in [{lo:g}, {hi:g}]" for k, (lo, hi) in result.box.items())
    lines = [f"robust analysis of {result.design.name} over {box}"]
    cert = result.local
    if cert is not None:
        at = ", ".join(f"{k} = {v:g}" for k, v in cert.operating_point.items())
        lines.append(f"{cert.label} certificate{f' at {at}' if at else ''}: {cert.status}: "
                     f"{cert.reason}")
        if cert.eigenvalue is not None:
            e = cert.eigenvalue
            lines.append(f"  unstable eigenvalue there: {e.real:.6g}{e.imag:+.6g}j")
    d = result.sampled.to_dict()
    lines.append(f"sampled: {d['runs']} runs ({d['corners']} corners, {d['latin_hypercube']} "
                 f"Latin-hypercube points, seed {d['seed']}), {d['diverged']} diverged")
    for key, what in (("worst_peak_error", "worst peak error"),
                      ("worst_steady_error", f"worst steady error (after t = "
                                             f"{d['settle_time']:g})")):
        if d[key] is not None:
            lines.append(f"  {what} of the runs that did not diverge: {d[key]:.6g}")
    if d["within_estimation_error_bound"] is not None:
        lines.append(f"  within the estimation bound {d['estimation_error_bound']:g}: "
                     f"{100 * d['within_estimation_error_bound']:.1f} % of the runs")
    if (note := result.sampled.left_out_text()) is not None:
        lines.append(f"  {note}")
    for w in d["witnesses"][:10]:
        values = ", ".join(f"{k} = {w[k]:.6g}" for k in result.box)
        state = "diverged" if w["diverged"] else "left the domain"
        lines.append(f"  witness ({w['kind']}): {values}: {state}")
    if result.gain is not None:
        g = result.gain
        found = "none" if g.gain is None else f"{g.gain:.6g}"
        lines.append(f"gain search ({g.key}, peak error within {g.max_error:g}): {found} "
                     f"({g.reason}; {len(g.tried)} tried)")
    return "\n".join(lines) + "\n"


__all__ = ["LABEL", "RobustResult", "certificate", "robust", "summary_text", "uncertain_box"]
