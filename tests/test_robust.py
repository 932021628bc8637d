"""The robust analysis (#23 item 5): the local (linearised) certificate by interval
Routh–Hurwitz, the sampled analysis over the box with its witnesses, the gain search, and the
command."""
from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import dobc_sym
from dobc_sym.cli import main
from dobc_sym.robustness import robust
from dobc_sym.robustness.local import certify, positive_over

from conftest import EXAMPLES

# x1' = x2, x2' = b u + w, y = x1; nominal b = 1; alpha = -x1 - 2 x2, p0 = 1.  By hand: phi = x2,
# n = 1, beta = -1/b_nominal = -1, so u = -x1 - 2 x2 - w_hat, and in the states (x1, x2, w_hat)
# with w = 0 the true plant gives w_hat' = p0 (dw_eq - w_hat), w_eq = (b - 1) u:
#   det(sI - A) = s^3 + b(k2 + p0) s^2 + b(p0 k2 + k1) s + p0 b k1 = s^3 + 3b s^2 + 3b s + b
# (k1 = 1, k2 = 2, p0 = 1).  Routh-Hurwitz: 3b > 0, b > 0 and 3b * 3b > b, i.e. b > 1/9.
GAIN = """name = "gain2"
states = ["x1", "x2"]
[parameters]
b = {{ value = 1.0, range = [{lo}, {hi}] }}
[dynamics]
f  = ["x2", "0"]
g1 = ["0", "b"]
g2 = ["0", "1"]
h  = "x1"
[observer]
p0 = 1.0
[controller]
alpha = "-x1 - 2*x2"
"""


def _gain_design(tmp_path, lo, hi):
    path = tmp_path / "gain2.toml"
    path.write_text(GAIN.format(lo=lo, hi=hi))
    return dobc_sym.derive(dobc_sym.load_model(path))


def _hand_roots(b):
    return np.roots([1.0, 3 * b, 3 * b, b])


def test_the_polynomial_is_the_hand_computed_one(tmp_path):
    cert = certify(_gain_design(tmp_path, 0.5, 2.0))
    assert cert.coefficients == ("3*b", "3*b", "b")
    assert cert.conditions == ("3*b", "9*b**2 - b", "b")     # Δ1, Δ2 = 9b² − b, a3
    assert cert.status == "certified" and cert.label == "local (linearised)"
    assert cert.operating_point == {"x1": 0.0, "x2": 0.0}


def test_a_coefficient_crossing_zero_is_refuted_where_it_is_negative(tmp_path):
    cert = certify(_gain_design(tmp_path, -0.5, 2.0))   # 3b < 0 for b < 0, inside the box
    assert cert.status == "refuted"
    b = cert.witness["b"]
    assert b == -0.5 and 3 * b < 0               # the corner: every coefficient negative there
    # the unstable eigenvalue is a root of the hand polynomial s^3 - 1.5 s^2 - 1.5 s - 0.5
    assert cert.eigenvalue.real > 0
    assert np.min(np.abs(_hand_roots(b) - cert.eigenvalue)) < 1e-9


def test_positive_coefficients_but_a_negative_hurwitz_determinant(tmp_path):
    # b in [0.05, 2]: every coefficient is positive, but 9b² − b < 0 for b < 1/9
    cert = certify(_gain_design(tmp_path, 0.05, 2.0))
    assert cert.status == "refuted" and cert.witness["b"] < 1 / 9
    assert cert.eigenvalue.real >= -1e-12
    assert np.max(_hand_roots(cert.witness["b"]).real) >= -1e-12


def test_branch_and_bound_finds_an_interior_witness():
    import sympy as sp
    t = sp.Symbol("t", real=True)
    # (t - 1/2)^2 + 0.01 - 0.02 = (t - 1/2)^2 - 0.01 < 0 only for |t - 1/2| < 0.1: interior
    verdict, point = positive_over((t - sp.Rational(1, 2)) ** 2 - sp.Rational(1, 100),
                                   {t: (0.0, 1.0)})
    assert verdict == "refuted" and abs(point[t] - 0.5) < 0.1
    assert positive_over((t - 2) ** 2, {t: (0.0, 1.0)}) == ("certified", {})


# -- the Duffing oscillator under a 20 N step load (#23: kt a few per cent above 1 diverges)

def _duffing_step(tmp_path, lo, hi):
    text = (EXAMPLES / "duffing.toml").read_text()
    text = text.replace("kt = 1.0 ", f"kt = {{ value = 1.0, range = [{lo}, {hi}] }} ")
    head = text[:text.index("[simulation]")]
    path = tmp_path / "duffing_step.toml"
    path.write_text(head + '[simulation]\nt_final = 5.0\ndt = 0.01\nreferences = { yd = "0" }\n'
                    "disturbance = { t = [0.0, 1.0, 1.01], w = [0.0, 0.0, 20.0] }\n")
    return path


def _hand_duffing_diverges(kt: float) -> bool:
    """The closed loop written by hand from the paper (m x'' + c x' + f1 x + f3 x^3 = kt u + w,
    the observer and law at the nominal m = kt = 1, p0 = 5), integrated by scipy."""
    c, f1, f3, k0, k1, p0 = 5.0, 100.0, 5e5, 16.0, 99.0, 5.0

    def w(t):
        return float(np.interp(t, [0.0, 1.0, 1.01], [0.0, 0.0, 20.0]))

    def rhs(t, s):
        x1, x2, z = s
        w_hat = z + p0 * x2
        u = (k1 * (0 - x1) - k0 * x2) + (c * x2 + f1 * x1 + f3 * x1 ** 3) - w_hat
        drift = -c * x2 - f1 * x1 - f3 * x1 ** 3
        return [x2, drift + kt * u + w(t), -p0 * w_hat - p0 * (drift + u)]

    big = lambda t, s: abs(s[0]) - 10.0  # noqa: E731   (the nominal peak is 0.094)
    big.terminal = True
    sol = solve_ivp(rhs, (0.0, 5.0), [0.0, 0.0, 0.0], rtol=1e-9, atol=1e-12, max_step=0.005,
                    events=big)
    return sol.status != 0 or bool(sol.t_events[0].size)


def test_the_hand_model_diverges_a_few_per_cent_above_nominal():
    assert not _hand_duffing_diverges(1.0) and not _hand_duffing_diverges(1.01)
    assert _hand_duffing_diverges(1.03) and _hand_duffing_diverges(1.05)


def test_a_box_with_a_diverging_plant_gives_its_witnesses(tmp_path):
    design = dobc_sym.derive(dobc_sym.load_model(_duffing_step(tmp_path, 0.9, 1.05)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = robust(design, samples=12, seed=3, progress=False)
    # linearised at the origin the loop is Hurwitz for every kt > 0 (by hand at kt = 1 the
    # polynomial is (s² + 16 s + 99)(s + 5)): certified, and labelled as local
    assert result.local.status == "certified" and result.local.label == "local (linearised)"
    d = result.to_dict()["sampled"]
    assert d["runs"] == 14 and d["corners"] == 2 and d["diverged"] >= 1
    kts = [w["kt"] for w in d["witnesses"]]
    assert kts[0] == 1.05 and d["witnesses"][0]["kind"] == "corner"   # the corner, listed first
    # every witness is above the threshold the hand model puts between 1.01 and 1.03, every
    # run that did not diverge is below it
    assert all(kt > 1.01 for kt in kts) and 1.05 in kts
    ok = result.sampled.samples[~result.sampled.diverged, 0]
    assert ok.size and np.all(ok < 1.03)


def test_a_safe_box_has_no_witness(tmp_path):
    design = dobc_sym.derive(dobc_sym.load_model(_duffing_step(tmp_path, 0.9, 1.0)))
    result = robust(design, samples=6, seed=0, local=False, progress=False)
    d = result.to_dict()
    assert d["local"] is None and d["sampled"]["diverged"] == 0 and d["sampled"]["witnesses"] == []
    # the nominal run's peak error is 0.0935 (the step of 20 N against k1 = 99 and the
    # observer's lag); a smaller kt brings less of the cubic mismatch: the worst is near it
    assert 0.05 < d["sampled"]["worst_peak_error"] < 0.1


def test_the_gain_search_brackets_the_smallest_passing_gain(tmp_path):
    design = dobc_sym.derive(dobc_sym.load_model(_duffing_step(tmp_path, 0.9, 1.05)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = robust(design, samples=4, seed=0, local=False, find_gain=True,
                        max_error=0.1, progress=False)
    g = result.gain
    assert g.key == "p0" and g.gain is not None and g.gain > 5.0   # p0 = 5 lets kt = 1.05 diverge
    tried = {t[0]: t[3] for t in g.tried}
    assert tried[5.0] is False and tried[g.gain] is True
    below = max(v for v, ok in tried.items() if not ok and v < g.gain)
    assert g.gain / below < 1.02                      # six geometric bisections of a doubling


def test_the_command(tmp_path, capsys):
    path = _duffing_step(tmp_path, 0.9, 1.0)
    csv_file = tmp_path / "runs.csv"
    assert main(["robust", str(path), "--samples", "3", "--json", "--csv", str(csv_file)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["box"] == {"kt": [0.9, 1.0]} and doc["local"]["label"] == "local (linearised)"
    rows = csv_file.read_text().splitlines()
    assert rows[0].startswith("run,kind,kt,peak_error") and len(rows) == 1 + 2 + 3
    png = tmp_path / "robust.png"
    assert main(["robust", str(path), "--samples", "2", "--no-local", "--plot", str(png)]) == 0
    assert "sampled: 4 runs (2 corners, 2 Latin-hypercube points" in capsys.readouterr().out
    from dobc_sym.ownership import _png_is_ours
    assert _png_is_ours(png.read_bytes())     # a figure dobc-sym wrote (it may replace it)
    assert dobc_sym.robust is robust


@pytest.mark.parametrize("argv, message", [
    (["--map", "kt,q"], "'q' is not an uncertain parameter (those with a range: kt)"),
    (["--map", "kt"], "the map takes two different uncertain parameters"),
    (["--find-gain"], "--find-gain and --max-error E go together"),
    (["--max-error", "0.1"], "--find-gain and --max-error E go together"),
    (["--seed", "-1"], "--seed must be a non-negative integer"),
    (["--samples", "-2"], "the number of samples must be a non-negative integer"),
])
def test_bad_options_are_one_line_errors(tmp_path, capsys, argv, message):
    assert main(["robust", str(_duffing_step(tmp_path, 0.9, 1.0)), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_a_model_without_ranges_and_the_model_as_output(tmp_path, capsys):
    assert main(["robust", str(EXAMPLES / "duffing.toml")]) == 2
    assert "the model gives no parameter ranges" in capsys.readouterr().err
    path = _duffing_step(tmp_path, 0.9, 1.0)
    before = path.read_bytes()
    assert main(["robust", str(path), "--csv", str(path)]) == 2
    assert path.read_bytes() == before


def test_the_report_has_a_robustness_section_only_with_ranges(tmp_path):
    from dobc_sym.reporting.document import build
    doc = build(_gain_design(tmp_path, -0.5, 2.0), version="x", simulation=False)
    robust_section = [s for s in doc.sections if s.title == "Robustness over the parameter box"]
    assert len(robust_section) == 1
    items = {i.key: i for i in robust_section[0].items}
    # the lumped disturbance of the gain model by hand: g2 known, w_eq = w + (b − 1)·u
    import sympy as sp
    b, u, w = sp.symbols("b u w", real=True)
    assert sp.simplify(items["robust.w_eq"].expr - (w + (b - 1) * u)) == 0
    assert items["robust.local"].text.startswith("refuted at x1 = 0, x2 = 0")
    assert "b = -0.5" in items["robust.local"].text
    plain = build(dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml")), version="x",
                  simulation=False)
    assert all(s.title != "Robustness over the parameter box" for s in plain.sections)


def test_an_operating_point_that_moves_with_the_parameters_is_skipped(tmp_path):
    # x2' = a + u + w: at the origin (u = -x1 - 2 x2 - w_hat = 0) x2' = a, which is 0 only at
    # a = 0, and the observer (nominal a = 1) sees w_eq = a - 1: w_hat' = p0 (a - 1), 0 only at
    # a = 1: not an equilibrium for every a in [0.5, 1.5], so no certificate is claimed
    text = GAIN.format(lo=0.5, hi=2.0).replace('f  = ["x2", "0"]', 'f  = ["x2", "a"]')
    text = text.replace("[dynamics]", "a = { value = 1.0, range = [0.5, 1.5] }\n[dynamics]")
    path = tmp_path / "drift.toml"
    path.write_text(text)
    cert = certify(dobc_sym.derive(dobc_sym.load_model(path)))
    assert cert.status == "skipped" and "at x1 = 0, x2 = 0: x2, z move" in cert.reason
    assert "is an equilibrium" in cert.reason


def _two():
    """Two copies of the gain plant side by side (a vector model: m = q = 2), the second with
    its gain known: x2' = b u1 + w1, x4' = u2 + w2."""
    import sympy as sp
    x1, x2, x3, x4, u1, u2, w1, w2, b = sp.symbols("x1 x2 x3 x4 u1 u2 w1 w2 b", real=True)
    return dobc_sym.ControlAffineSystem(
        states=[x1, x2, x3, x4], inputs=[u1, u2], disturbances=[w1, w2],
        parameters={b: {"value": 1.0, "range": (0.5, 2.0)}},
        f=[x2, 0, x4, 0], g1=sp.Matrix([[0, 0], [b, 0], [0, 0], [0, 1]]),
        g2=sp.Matrix([[0, 0], [1, 0], [0, 0], [0, 1]]), h=[x1, x3], p0=sp.eye(2),
        alpha=[-x1 - 2 * x2, -x3 - 2 * x4],
        simulation={"t_final": 10.0, "disturbance": {"t": [0.0, 1.0, 1.01],
                                                     "w1": [0.0, 0.0, 1.0],
                                                     "w2": [0.0, 0.0, 1.0]}})


def test_a_vector_model_two_copies_of_the_gain_plant(tmp_path):
    import sympy as sp
    from dobc_sym.design.lumped import lumped_disturbance
    design = dobc_sym.derive(_two())
    b, u1, w1, w2 = sp.symbols("b u1 w1 w2", real=True)
    w_eq = lumped_disturbance(design).w_eq       # by hand: channel 1 as GAIN, channel 2 exact
    assert sp.simplify(w_eq[0] - (w1 + (b - 1) * u1)) == 0 and sp.simplify(w_eq[1] - w2) == 0
    result = robust(design, samples=2, progress=False)
    # by hand: (s³ + 3b s² + 3b s + b)(s + 1)³, the two decoupled channels' polynomials
    s = sp.Symbol("s")
    want = sp.Poly(sp.expand((s**3 + 3*b*s**2 + 3*b*s + b) * (s + 1) ** 3), s).all_coeffs()[1:]
    got = [sp.sympify(c, locals={"b": b}) for c in result.local.coefficients]
    assert [sp.expand(g - w) for g, w in zip(got, want)] == [0] * 6
    assert result.local.status == "certified"          # b in [0.5, 2] > 1/9
    assert result.to_dict()["sampled"]["diverged"] == 0


def test_a_range_the_plant_does_not_use_is_said_to_change_nothing(tmp_path):
    text = GAIN.format(lo=0.5, hi=2.0).replace('alpha = "-x1 - 2*x2"', 'alpha = "-k*x1 - 2*x2"')
    text = text.replace("[dynamics]", "k = { value = 1.0, range = [0.5, 1.5] }\n[dynamics]")
    path = tmp_path / "k.toml"
    path.write_text(text)
    design = dobc_sym.derive(dobc_sym.load_model(path))
    with pytest.warns(dobc_sym.SimulationWarning, match="the range of k changes nothing"):
        robust(design, samples=0, local=False, progress=False)


def test_the_gain_search_of_a_vector_model_varies_its_bandwidth():
    import dataclasses
    import sympy as sp
    system = _two()
    with pytest.raises(dobc_sym.ModelError, match="varies its bandwidth"):
        robust(dobc_sym.derive(system), samples=0, local=False, find_gain=True,
               max_error=0.5, progress=False)
    banded = dataclasses.replace(system, p0=None, bandwidth=1.0,
                                 input=sp.Symbol("u", real=True),
                                 disturbance=sp.Symbol("w", real=True))
    g = robust(dobc_sym.derive(banded), samples=0, local=False, find_gain=True, max_error=0.5,
               progress=False).gain
    tried = dict((v, ok) for v, _, _, ok in g.tried)
    assert g.key == "bandwidth" and tried[1.0] is False and tried[g.gain] is True
    # a faster observer, a smaller peak: the errors tried fall as the bandwidth grows
    errors = [e for _, e, _, _ in g.tried]
    assert errors == sorted(errors, reverse=True)


@pytest.mark.parametrize("ending, head", [(".svg", b"<?xml"), (".pdf", b"%PDF-")])
def test_the_figure_is_written_in_the_format_its_name_ends_with(tmp_path, capsys, ending, head):
    """robust --plot x.svg wrote PNG bytes under that name (found by the ownership helper):
    the figure is now SVG or PDF by the ending, as simulate's --plot is."""
    path = _duffing_step(tmp_path, 0.9, 1.0)
    out = tmp_path / f"robust{ending}"
    assert main(["robust", str(path), "--samples", "0", "--no-local", "--plot", str(out)]) == 0
    data = out.read_bytes()
    assert data.startswith(head) and b"\x89PNG" not in data[:8]
    assert b"dobc-sym" in data                # dobc-sym's mark, by which it may replace it


def test_a_figure_name_of_another_ending_is_refused_before_the_work(tmp_path, capsys):
    """A guard (it passed before): the ending is checked with the other named files."""
    path = _duffing_step(tmp_path, 0.9, 1.0)
    assert main(["robust", str(path), "--plot", str(tmp_path / "robust.txt")]) == 2
    err = capsys.readouterr().err
    assert "--plot writes a PNG, SVG or PDF file" in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]
