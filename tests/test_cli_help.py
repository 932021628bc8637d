"""`dobc-sym --help` and each command's help stand alone (issue #13, item 13)."""
import re

import pytest

from conftest import ROOT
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
    assert 'README.md, section "The model file"' in " ".join(model.split())
    assert "## The model file\n" in (ROOT / "README.md").read_text()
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
