"""The dobc-sym command: derive output, JSON contract, errors as one line with exit status 2."""
import json
import os
import subprocess
import sys

import pytest

from conftest import ROOT

from dobc_sym.cli import main

KEYS = {"name", "states", "relative_degree", "output_derivative", "n", "n0", "p", "l", "p0",
        "observer", "matched", "g0", "beta", "control", "estimation_error_bound"}


def test_derive_text(duffing_path, capsys):
    assert main(["derive", str(duffing_path)]) == 0
    out = capsys.readouterr().out
    assert "relative degree rho (w to h)      : 2" in out
    assert "n = L_g2 L_f^(rho-1) h            : 1/m" in out
    assert "beta = -g0  (Theorem 3)           : -1/kt" in out


def test_derive_json_has_every_key(duffing_path, capsys):
    assert main(["derive", str(duffing_path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert KEYS <= set(data)
    assert data["observer"].keys() == {"z_dot", "w_hat"}
    assert isinstance(data["n0"], (int, float)) and isinstance(data["p0"], (int, float))


def test_python_m_and_exit_status(duffing_path, tmp_path):
    ok = subprocess.run([sys.executable, "-m", "dobc_sym", "derive", str(duffing_path), "--json"],
                        capture_output=True, text=True, cwd=ROOT)
    assert ok.returncode == 0 and json.loads(ok.stdout)["relative_degree"] == 2
    bad = tmp_path / "bad.toml"
    bad.write_text(duffing_path.read_text().replace('h  = "x1"', 'h  = "x1.__class__"'))
    res = subprocess.run([sys.executable, "-m", "dobc_sym", "derive", str(bad)],
                         capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.count("\n") == 1
    assert res.stderr.startswith(f"error: {bad}: dynamics.h: Attribute is not allowed")


@pytest.mark.parametrize("edit, words", [
    (('p0 = 5.0', 'p0 = -5.0'), "wrong sign"),
    (('g2 = ["0", "1/m"]', 'g2 = ["1", "0"]'), "not matched"),
    (('h  = "x1"', 'h  = "x1 + q"'), "dynamics.h: unknown name 'q'"),
    (('states = ["x1", "x2"]', 'states = "x1"'), "states: must be a non-empty list"),
])
def test_errors_are_one_line_exit_2(duffing_path, tmp_path, capsys, edit, words):
    bad = tmp_path / "duffing.toml"
    bad.write_text(duffing_path.read_text().replace(*edit))
    assert main(["derive", str(bad), "--json"]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.startswith(f"error: {bad}: ") and words in cap.err
    assert cap.err.count("\n") == 1


@pytest.mark.parametrize("item", ["m", "m=", "m=much", "=0.1x"])
def test_a_vary_item_that_is_not_name_equals_fraction_is_refused(duffing_path, capsys, item):
    assert main(["simulate", str(duffing_path), "--monte-carlo", "2", "--vary", item]) == 2
    err = capsys.readouterr().err
    assert err == f"error: {duffing_path}: --vary takes NAME=FRACTION, not {item!r}\n"


def test_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as ex:
        main(["frobnicate"])
    assert ex.value.code == 2 and capsys.readouterr().err.startswith("error: ")


def test_hostile_model_runs_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for text in ["__import__('os').system('touch CANARY')",
                 "(lambda: open('CANARY', 'w'))()",
                 "[c for c in ().__class__.__base__.__subclasses__()]"]:
        path = tmp_path / "evil.toml"
        path.write_text(f'states = ["x"]\n[dynamics]\nf = ["-x"]\ng1 = ["1"]\ng2 = ["1"]\n'
                        f'h = "{text}"\n[observer]\np0 = 1.0\n')
        assert main(["derive", str(path)]) == 2
        assert "dynamics.h" in capsys.readouterr().err
    assert not (tmp_path / "CANARY").exists()


def test_generate_from_python_matches_the_command(duffing_path, tmp_path):
    """dobc_sym.generate gives the command's files, in memory and written, through one registry."""
    import dobc_sym
    from dobc_sym.backends.base import BACKENDS
    from dobc_sym.errors import CodegenError

    design = dobc_sym.derive(dobc_sym.load_model(duffing_path))
    assert set(BACKENDS) == {"c", "casadi", "casadi-c", "fmu"}
    files = dobc_sym.generate(design, "c", discretization="euler")
    assert sorted(files) == ["README.md", "duffing_dobc.c", "duffing_dobc.h"]
    assert all(isinstance(v, bytes) for v in files.values())
    assert b"euler" in files["duffing_dobc.h"]
    out = tmp_path / "gen"
    assert main(["generate", str(duffing_path), "--target", "c", "--discretization", "euler",
                 "--out", str(out)]) == 0
    assert all((out / k).read_bytes() == v for k, v in files.items())
    written = dobc_sym.generate(design, "casadi", out=tmp_path / "ca")
    assert sorted(p.name for p in (tmp_path / "ca").iterdir()) == sorted([*written, ".dobc-sym.json"])
    with pytest.raises(CodegenError, match="unknown target 'fmi'"):
        dobc_sym.generate(design, "fmi")
    with pytest.raises(CodegenError, match="takes no options, not 'discretization'"):
        dobc_sym.generate(design, "casadi", discretization="euler")


@pytest.mark.parametrize("budget", ["inf", "1e308", "1e12"])
def test_a_huge_time_budget_is_no_limit_in_practice(duffing_path, capsys, budget):
    """#20 item 7: --time-budget inf or 1e308 raised OverflowError from the interval timer."""
    assert main(["derive", str(duffing_path), "--time-budget", budget]) == 0
    assert "relative degree rho (w to h)      : 2" in capsys.readouterr().out


@pytest.mark.parametrize("command, epoch", [
    (["derive"], "99999999999999999999"), (["derive"], "1e30"), (["derive"], "abc"),
    (["simulate", "--json", "{out}/s.json"], "1e30"),
    (["generate", "--target", "c", "--out", "{out}/c"], "99999999999999999999"),
    (["report", "-o", "{out}/r.md", "--no-simulation"], "99999999999999999999")])
def test_a_bad_source_date_epoch_is_refused_before_scipy_reads_it(duffing_path, tmp_path,
                                                                   command, epoch):
    """numpy's f2py reads SOURCE_DATE_EPOCH when scipy is imported: in a fresh process (scipy
    not yet loaded) a bad value was an internal error (exit 1); it is one line, exit 2 (#20 item 1)."""
    out = tmp_path / "out"
    args = [command[0], str(duffing_path)] + [a.format(out=out) for a in command[1:]]
    res = subprocess.run([sys.executable, "-m", "dobc_sym", *args], capture_output=True,
                         text=True, cwd=ROOT, env={**os.environ,
                                                   "SOURCE_DATE_EPOCH": epoch})
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and "SOURCE_DATE_EPOCH" in res.stderr
    assert "internal error" not in res.stderr and not out.exists()
