"""`dobc-sym --help` and each command's help stand alone (issue #13, item 13)."""
import re

import pytest

from dobc_sym.cli import _DISCRETIZATIONS, main
from dobc_sym.design.discrete import DEFAULT, DISCRETIZATIONS


@pytest.fixture(autouse=True)
def terminal(monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")  # argparse fills the options to the terminal's width


def help_text(capsys, *args) -> str:
    with pytest.raises(SystemExit) as info:
        main([*args, "--help"])
    assert info.value.code == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("command", [[], ["derive"], ["generate"], ["simulate"]])
def test_help_names_the_model_file_and_the_exit_statuses(capsys, command):
    text = help_text(capsys, *command)
    paragraphs = text.split("\n\n")
    model = next(p for p in paragraphs if p.startswith("MODEL.toml is a TOML model file"))
    for table in ("[parameters]", "[dynamics]", "[observer]", "[domain]", "[controller]",
                  "[simulation]", "`states`", "`input`", "`disturbance`"):
        assert table in model
    # #24 item 8: the help stands alone for a pip user (no README there): it names the page
    # with every key's meaning instead
    assert "README" not in text and "`dobc-sym help model`" in " ".join(model.split())
    status = " ".join(next(p for p in paragraphs if p.startswith("Exit status")).split())
    assert "0 success; 2 bad input" in status and "1 an internal error" in status
    assert "`python -m dobc_sym` is the same command" in status
    assert all(len(line) <= 79 for line in text.splitlines())


def test_each_command_says_what_it_prints(capsys):
    assert "Prints every quantity of the design, one a line" in help_text(capsys, "derive")
    gen = " ".join(help_text(capsys, "generate").split())
    assert "prints one line: `wrote N files to DIR: FILE, ...`" in gen
    sim = " ".join(help_text(capsys, "simulate").split())
    assert "Without --json it prints the summary as one JSON object on stdout" in sim
    assert "with --json FILE it writes the summary there and prints nothing" in sim


def test_discretization_choices_are_the_registry(capsys):
    assert _DISCRETIZATIONS[0] == DEFAULT and set(_DISCRETIZATIONS) == set(DISCRETIZATIONS)
    text = help_text(capsys, "generate")
    assert "[--discretization {lowpass,euler,rk4}]" in text
    for d in DISCRETIZATIONS.values():  # each method's summary, from its registry entry
        assert f"{d.name}: {d.summary}" in " ".join(text.split())


def test_unknown_discretization_is_one_line_exit_2(capsys, duffing_path, tmp_path):
    assert main(["generate", str(duffing_path), "--target", "c", "--out", str(tmp_path / "o"),
                 "--discretization", "bogus"]) == 2
    assert capsys.readouterr().err == (
        f"error: {duffing_path}: --discretization: unknown discretization 'bogus' "
        "(known: euler, rk4, lowpass)\n")
    assert not (tmp_path / "o").exists()


def test_discretization_for_another_target_is_still_refused(capsys, duffing_path, tmp_path):
    assert main(["generate", str(duffing_path), "--target", "casadi", "--out",
                 str(tmp_path / "o"), "--discretization", "euler"]) == 2
    assert re.fullmatch(r"error: .*duffing.toml: --discretization applies to --target c and fmu only\n",
                        capsys.readouterr().err)


def test_generate_flags_are_the_option_fields_of_the_targets(capsys):
    """#21 item 6: `generate`'s option flags are built from the targets' config fields: the
    public fields are discretization (CConfig, FmuConfig) and source_only (FmuConfig), and the
    help shows exactly those flags besides --target, --out and --force."""
    from dobc_sym.backends.base import BACKENDS, options
    assert list(options()) == ["discretization", "source_only"]
    assert BACKENDS["c"].options == ("discretization",)
    assert BACKENDS["casadi"].options == ()
    text = help_text(capsys, "generate")
    flags = set(re.findall(r"^  (?:-h, )?(--[a-z-]+)", text, flags=re.M))
    assert flags == {"--help", "--time-budget", "--target", "--out", "--discretization",
                     "--source-only", "--force"}


def _mentions(text: str, key: str) -> bool:
    return re.search(rf"(?<![A-Za-z0-9_]){re.escape(key)}(?![A-Za-z0-9_])", text) is not None


def test_help_lists_every_table_and_key(capsys):
    """#24 item 8: every table and key a model file takes is in each command's help and on
    `dobc-sym help model`, from the one list (model/keys.py): the top-level tables, [observer],
    [controller], [simulation] (the scenario's fields) and its disturbance table, and the keys
    of this wave (noise, seed, u_min/u_max, compare, ladrc, disturbance_model, ranges)."""
    from dobc_sym.model.keys import OBSERVER_KEYS, TOP_KEYS
    from dobc_sym.sim.scenario import FIELDS
    keys = {*TOP_KEYS, *OBSERVER_KEYS, "P0", *FIELDS, "references", "alpha", "kind", "poles",
            "coefficients", "equilibrium", "u_min", "u_max", "noise", "seed", "compare",
            "ladrc", "range", "bandwidth", "noise_std", "noise_dt", "expression", "f", "g1",
            "g2", "h"}
    summary = " ".join(help_text(capsys, "derive").split())
    assert main(["help", "model"]) == 0
    page = capsys.readouterr().out
    for text in (summary, " ".join(page.split())):
        missing = sorted(k for k in keys if not _mentions(text, k))
        assert missing == []
        for table in ("[parameters]", "[definitions]", "[dynamics]", "[observer]",
                      "[disturbance_model]", "[domain]", "[controller]", "[simulation]",
                      "[simulation.disturbance]"):
            assert table in text
    assert "README" not in page
    assert all(len(line) <= 79 for line in page.splitlines())
    # the page says what a key means, not only its name: the run's defaults, the noise
    flat = " ".join(page.split())
    assert "default 10 s from x0 = 0, every reference 0, no disturbance" in flat
    assert "`noise` = { STATE = standard deviation }" in flat


def test_help_topic_is_checked(capsys):
    with pytest.raises(SystemExit) as info:
        main(["help", "models"])
    assert info.value.code == 2
    assert "invalid choice: 'models'" in capsys.readouterr().err


def test_simulate_says_what_it_runs_without_a_scenario(capsys, tmp_path):
    import warnings
    import dobc_sym
    from dobc_sym.sim import DefaultScenarioWarning
    from support.integrator import INTEGRATOR, derive_text
    d = derive_text(tmp_path, INTEGRATOR + '[controller]\nalpha = "-2*x"\n', "bare.toml")
    path = tmp_path / "bare.toml"
    with pytest.warns(DefaultScenarioWarning) as got:
        dobc_sym.simulate(d, dt=0.1)
    (w,) = got
    assert str(w.message) == (
        "the model has no [simulation] table: simulating for t_final = 10 s, from x0 = 0, "
        "with every reference 0, with no disturbance (w = 0) (give a [simulation] table, a "
        "scenario, t_final=, x0=, references=, disturbance=)")
    with warnings.catch_warnings():
        warnings.simplefilter("error", DefaultScenarioWarning)
        dobc_sym.simulate(d, scenario=dobc_sym.sim.Scenario(x0=(0.0,), t_final=1.0))
    assert main(["simulate", str(path), "--t-final", "1", "--x0", "0.5",
                 "--json", str(tmp_path / "s.json")]) == 0
    assert capsys.readouterr().err == (
        f"warning: {path}: the model has no [simulation] table: simulating at dt = 0.01 s, with "
        "every reference 0, with no disturbance (w = 0) (give a [simulation] table, --dt)\n")
