"""Where a Monte Carlo's plant samples lie (#31 item 1): about the scenario's true plant, never
outside a parameter's declared range, never a fraction of 0.

The model: m x'' = -c x' - x - x^3 + kt u + w with m = 1 in [0.7, 1.4] and c = 0.5 in
[0.2, 1.0] for the design, and a true plant m = 1.3, c = 0.3 ([simulation] plant).  By hand:
c = 0.3 ± 20 % spans [0.24, 0.36]; m = 1.3 ± 60 % spans [0.52, 2.08], outside [0.7, 1.4]; the
widest spread of m about 1.3 within the range is 0.1/1.3 = 0.076923 (1.3 ± 0.1 = [1.2, 1.4]).
"""
import json

import numpy as np
import pytest

import dobc_sym
from dobc_sym.cli import main
from dobc_sym.sim import parameter_samples
from support.uncertain import uncertain_model

MODEL = uncertain_model("uncertain", 4.0)
#: a parameter whose value is 0 (the true plant's too): a relative spread of it varies nothing
ZERO = MODEL.replace('kt = 2.0', 'kt = 2.0\na = { value = 0.0, range = [-1.0, 1.0] }').replace(
    '"(-c*x2 - x1 - x1**3)/m"', '"(-c*x2 - x1 - x1**3 + a*x1)/m"')


@pytest.fixture(scope="module")
def design(tmp_path_factory):
    path = tmp_path_factory.mktemp("uncertain") / "model.toml"
    path.write_text(MODEL)
    return dobc_sym.derive(dobc_sym.load_model(path))


def _batch(write_model, tmp_path, capsys, *flags, text=MODEL):
    """(exit code, the summary, the runs CSV's rows as dicts, stderr) of a 8-run batch."""
    path, runs = write_model(text), tmp_path / "runs.csv"
    code = main(["simulate", str(path), "--monte-carlo", "8", "--jobs", "1",
                 "--runs-csv", str(runs), *flags])
    out, err = capsys.readouterr()
    if code:
        return code, None, None, err
    lines = runs.read_text().splitlines()
    rows = [dict(zip(lines[0].split(","), (float(v) if v else None for v in r.split(","))))
            for r in lines[1:]]          # an empty cell: no [domain] box
    return code, json.loads(out), rows, err


def test_the_runs_are_centred_on_the_true_plant(write_model, tmp_path, capsys):
    code, summary, rows, _ = _batch(write_model, tmp_path, capsys, "--vary", "c=0.2")
    assert code == 0 and len(rows) == 8
    c = np.array([r["plant.c"] for r in rows])
    assert np.all((0.24 <= c) & (c <= 0.36))              # 0.3 ± 20 %, not 0.5 ± 20 %
    assert c.min() < 0.3 < c.max()
    assert all(r["plant.m"] == 1.3 and r["plant.kt"] == 2.0 for r in rows)  # the true plant's
    entry = summary["monte_carlo"]["varied"]["plant"]["c"]
    assert entry["nominal"] == 0.5 and entry["centre"] == 0.3
    assert entry["range"] == pytest.approx([0.24, 0.36])
    assert entry["declared_range"] == [0.2, 1.0] and entry["source"] == "--vary"


def test_a_batch_of_no_spread_runs_the_single_runs_plant(write_model, tmp_path, capsys):
    # --vary c=0: every run is the true plant (m = 1.3, c = 0.3) the single run uses, so its
    # peak error is the single run's (at the design's m = 1, c = 0.5 it would differ)
    code, summary, rows, _ = _batch(write_model, tmp_path, capsys, "--vary", "c=0")
    assert code == 0
    assert all(r["plant.m"] == 1.3 and r["plant.c"] == 0.3 for r in rows)
    mc = summary["monte_carlo"]["peak_error_with_observer"]
    assert mc["min"] == pytest.approx(summary["peak_error_with_observer"], rel=1e-6)
    assert mc["max"] == pytest.approx(summary["peak_error_with_observer"], rel=1e-6)


def test_a_spread_outside_the_declared_range_is_a_one_line_error(write_model, tmp_path,
                                                                  capsys):
    code, _, _, err = _batch(write_model, tmp_path, capsys, "--vary", "m=0.6")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert ("--vary m=0.6: m = 1.3 ± 60 % spans [0.52, 2.08], outside its declared range "
            "[0.7, 1.4] (the widest spread within it: m=0.07692)") in err
    assert not (tmp_path / "runs.csv").exists()


def test_the_widest_spread_within_the_range_is_drawn_inside_it(design):
    # 1.3 * 1.0769 = 1.39997 fits, 1.3 * 1.077 = 1.4001 does not
    rows = parameter_samples(design, 2000, {"m": 0.0769}, seed=5)
    assert rows[:, 0].min() >= 1.3 * (1 - 0.0769) and rows[:, 0].max() <= 1.4
    assert rows[:, 0].max() > 1.39                          # the spread reaches the end
    with pytest.raises(dobc_sym.ModelError, match=r"spans \[1.1999, 1.4001\], outside"):
        parameter_samples(design, 2, {"m": 0.077})


def test_the_api_centres_on_the_models_true_plant_with_the_same_draws(design, tmp_path):
    # scenario=None: the model's [simulation] plant; the seed draws the same factors as about
    # the design's values (c/0.3 there = c/0.5 of the same model without a true plant)
    rows = parameter_samples(design, 6, {"c": 0.2}, seed=3)
    assert np.all(rows[:, 0] == 1.3) and np.all(rows[:, 2] == 2.0)
    path = tmp_path / "nominal.toml"
    path.write_text(MODEL.replace("plant = { m = 1.3, c = 0.3 }\n", ""))
    nominal = dobc_sym.derive(dobc_sym.load_model(path))
    about = parameter_samples(nominal, 6, {"c": 0.2}, seed=3)
    assert np.allclose(rows[:, 1] / 0.3, about[:, 1] / 0.5, rtol=1e-14)
    assert np.all(about[:, 0] == 1.0)


def test_the_default_spread_is_narrowed_to_the_declared_range(write_model, tmp_path, capsys):
    code, summary, rows, _ = _batch(write_model, tmp_path, capsys)
    assert code == 0
    plant = summary["monte_carlo"]["varied"]["plant"]
    assert plant["m"]["relative_spread"] == pytest.approx(0.1 / 1.3)
    assert plant["m"]["range"] == pytest.approx([1.2, 1.4])
    assert plant["m"]["source"] == "default, narrowed to fit in the declared range"
    assert plant["c"]["range"] == pytest.approx([0.24, 0.36]) and plant["c"]["source"] == "default"
    assert plant["kt"]["range"] == pytest.approx([1.6, 2.4])   # no declared range: 20 %
    m = np.array([r["plant.m"] for r in rows])
    assert np.all((1.2 <= m) & (m <= 1.4))
    assert "refused" in summary["monte_carlo"]["varied"]["outside_declared_range"]


def test_a_fraction_of_zero_is_an_error_and_the_default_leaves_it_out(write_model, tmp_path,
                                                                        capsys):
    code, _, _, err = _batch(write_model, tmp_path, capsys, "--vary", "a=0.5", text=ZERO)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "--vary a=0.5: a is 0 in the true plant, and a fraction of 0 varies nothing" in err
    code, summary, rows, _ = _batch(write_model, tmp_path, capsys, text=ZERO)
    assert code == 0 and all(r["plant.a"] == 0.0 for r in rows)
    varied = summary["monte_carlo"]["varied"]
    assert "a" not in varied["plant"] and "a" not in summary["monte_carlo"]["spread"]
    assert varied["plant_left_out"] == {"a": "its value is 0: a relative spread varies "
                                              "nothing"}
