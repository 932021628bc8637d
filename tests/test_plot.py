"""The figure (#24 item 6): PNG, SVG and PDF; one axis per quantity, or two with aligned
zeros; the time in seconds; readable for a vector model of 3 outputs and 3 disturbances."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest

pytest.importorskip("matplotlib")
from matplotlib.figure import Figure  # noqa: E402

import dobc_sym  # noqa: E402
from dobc_sym.cli import main  # noqa: E402
from dobc_sym.plot import align_zeros, to_bytes  # noqa: E402
from dobc_sym.sim import parameter_samples, simulate_batch  # noqa: E402
from support.integrator import INTEGRATOR, derive_text  # noqa: E402

THREE = """\
name = "three"
states = ["x1", "x2", "x3"]
inputs = ["u1", "u2", "u3"]
disturbances = ["d1", "d2", "d3"]
[dynamics]
f = ["0", "0", "0"]
g1 = [["1", "0", "0"], ["0", "1", "0"], ["0", "0", "1"]]
g2 = [["1", "0", "0"], ["0", "1", "0"], ["0", "0", "1"]]
h = ["x1", "x2", "x3"]
[observer]
P0 = 10
[controller]
alpha = ["-2*x1", "-2*x2", "-2*x3"]
[simulation]
t_final = 5.0
dt = 0.01
x0 = [0.1, 0.0, -0.1]
[simulation.disturbance]
t = [0.0, 1.0, 1.001, 5.0]
d1 = [0.0, 0.0, 1.0, 1.0]
d2 = "0.5*sin(t)"
"""


@pytest.fixture(scope="module")
def duffing_run():
    from conftest import EXAMPLES
    d = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))
    return dobc_sym.simulate(d)


def test_formats_from_the_command(duffing_path, tmp_path):
    for name in ("f.png", "f.svg", "f.pdf", "F.SVG"):
        assert main(["simulate", str(duffing_path), "--t-final", "2", "--json",
                     str(tmp_path / "s.json"), "--plot", str(tmp_path / name)]) == 0
    assert (tmp_path / "f.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    root = ET.fromstring((tmp_path / "f.svg").read_bytes())
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    assert (tmp_path / "F.SVG").read_bytes() == (tmp_path / "f.svg").read_bytes()
    pdf = (tmp_path / "f.pdf").read_bytes()
    assert pdf.startswith(b"%PDF-") and pdf.rstrip().endswith(b"%%EOF")
    assert b"dobc-sym" in pdf and b"Matplotlib" not in pdf     # no version in the bytes


def test_the_same_run_gives_the_same_bytes(duffing_run):
    for fmt in ("png", "svg", "pdf"):
        assert to_bytes(duffing_run.plot(), fmt) == to_bytes(duffing_run.plot(), fmt)


def test_errors_of_different_sizes_get_two_axes_with_aligned_zeros(duffing_run):
    fig = duffing_run.plot()
    assert isinstance(fig, Figure)
    w_axis, base, dobc = fig.axes          # the disturbance, the error's left and right axes
    assert w_axis.get_ylabel() == "w"
    assert base.get_ylabel() == "x1 − reference without observer"
    assert dobc.get_ylabel() == "x1 − reference with observer"
    assert base.get_xlabel() == "t [s]"
    # zero at the same height: the same share of each axis lies below it
    (b0, b1), (d0, d1) = base.get_ylim(), dobc.get_ylim()
    assert -b0 / (b1 - b0) == pytest.approx(-d0 / (d1 - d0), rel=1e-12)
    assert b0 < 0 < b1 and d0 < 0 < d1
    # each axis holds its curve: the baseline's peak 0.404, the DOBC's 0.00808 (README)
    assert 0.404 < b1 < 0.5 and 0.00808 < d1 < 0.01


def test_align_zeros_by_hand():
    fig = Figure()
    a = fig.subplots()
    b = a.twinx()
    a.plot([0, 1], [-1.0, 3.0])            # a quarter of its span below 0
    b.plot([0, 1], [-0.01, 0.001])         # 10/11 of its span below 0
    align_zeros(a, b, margin=0.0)
    # the larger share below zero, 10/11, for both: a spans [-30, 3], b [-0.01, 0.001]
    assert a.get_ylim() == pytest.approx((-30.0, 3.0))
    assert b.get_ylim() == pytest.approx((-0.01, 0.001))


def test_errors_of_the_same_size_share_one_axis(tmp_path):
    # x' = u + w with w = 0: both runs are e = e^(-2t), identical: one axis, two curves
    d = derive_text(tmp_path, INTEGRATOR + '[controller]\nalpha = "-2*x"\n[simulation]\n'
                    't_final = 3.0\nx0 = [1.0]\n')
    fig = dobc_sym.simulate(d).plot()
    assert len(fig.axes) == 2
    assert fig.axes[1].get_ylabel() == "error x − reference"
    assert len(fig.axes[1].get_lines()) == 2


def test_three_outputs_and_three_disturbances(tmp_path):
    path = tmp_path / "three.toml"
    path.write_text(THREE)
    d = dobc_sym.derive(dobc_sym.load_model(path))
    fig = dobc_sym.simulate(d).plot()
    panels = [ax for ax in fig.axes if ax.get_title()]     # twins carry no title
    assert len(panels) == 6
    assert [ax.get_ylabel() for ax in panels[:3]] == ["d1", "d2", "d3"]
    assert len({ax.get_title() for ax in panels}) == 6
    assert fig.axes[-1].get_xlabel() == "t [s]" or panels[-1].get_xlabel() == "t [s]"
    # d3 = 0: round-off in its estimate is not blown up into a signal (d1 steps to 1)
    lo, hi = panels[2].get_ylim()
    assert hi - lo > 0.05
    assert fig.get_size_inches()[1] == pytest.approx(6 * 2.6)      # 2.6 in per panel
    assert to_bytes(fig, "png").startswith(b"\x89PNG")


def test_monte_carlo_plot(duffing_run):
    d = duffing_run.design
    batch = simulate_batch(d, parameter_samples(d, 2, {"m": 0.1}), t_final=1.0, progress=False)
    fig = batch.plot(d)
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    assert fig.axes[-1].get_xlabel() == "t [s]"
    assert "2 Monte-Carlo runs" in fig.axes[0].get_title()
    both = dobc_sym.simulate(d, t_final=1.0).plot(batch)
    # w, the error, two envelopes: over 1 s the errors are of one size (below the ramp's
    # 4/(p0 k1) = 0.008 m with the observer, below 4 N/(m k1) = 0.04 m without: at most 5
    # times apart), so they share one axis
    assert len(both.axes) == 4
    assert np.isfinite(both.axes[-1].get_ylim()).all()
