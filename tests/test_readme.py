"""The README's examples are what the program does: every `$ dobc-sym ...` block is run and its
output compared, the model files it shows are the ones it runs, and the keys it lists exist."""
import json
import os
import re
import subprocess
import sys
import tomllib

import pytest

from conftest import EXAMPLES, ROOT

README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"^```(\w*)\n(.*?)^```$", README, flags=re.S | re.M)
COMMANDS = [body for lang, body in BLOCKS if not lang and body.startswith("$ dobc-sym ")]


def run(args: list[str], cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "dobc_sym", *args], capture_output=True,
                          text=True, cwd=cwd, env=env)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """The files the README's commands read: examples/, bad.toml (its text says how it is
    made) and every model file the README shows as a ```toml block headed ``# NAME.toml``."""
    tmp = tmp_path_factory.mktemp("readme")
    (tmp / "examples").symlink_to(EXAMPLES)
    duffing = (EXAMPLES / "duffing.toml").read_text()
    assert 'h  = "x1"' in duffing
    (tmp / "bad.toml").write_text(duffing.replace('h  = "x1"', 'h  = "x1.__class__"'))
    for lang, body in BLOCKS:
        head = re.match(r"# (\w+\.toml)", body)
        if lang == "toml" and head:
            (tmp / head.group(1)).write_text(body)
    return tmp


def test_the_readme_has_the_command_examples():
    firsts = {body.splitlines()[0] for body in COMMANDS}
    assert {"$ dobc-sym derive examples/duffing.toml", "$ dobc-sym derive bad.toml",
            "$ dobc-sym derive pend.toml"} <= firsts


@pytest.mark.parametrize("block", COMMANDS, ids=lambda b: b.splitlines()[0][2:])
def test_command_example_prints_what_the_readme_shows(folder, block):
    command, _, shown = block.partition("\n")
    res = run(command.split()[2:], folder)  # after "$ dobc-sym"
    assert res.stdout + res.stderr == shown
    assert res.returncode == (2 if shown.startswith("error: ") else 0)


def test_the_duffing_file_shown_is_the_example():
    shown = next(tomllib.loads(body) for lang, body in BLOCKS
                 if lang == "toml" and body.startswith('name = "duffing"'))
    real = tomllib.loads((EXAMPLES / "duffing.toml").read_text())
    for table, value in shown.items():  # the README leaves [domain] and [simulation] out
        assert real[table] == value, table


def _listed(after: str, until: str) -> set[str]:
    start = README.index(after)
    return set(re.findall(r"`([a-z_0-9]+)`", README[start:README.index(until, start)]))


def test_the_json_keys_listed_exist(folder):
    listed = _listed("`dobc-sym derive MODEL.toml --json` prints one JSON object",
                     "Expressions are strings")
    assert len(listed) >= 20
    data = json.loads(run(["derive", "examples/duffing.toml", "--json"], folder).stdout)
    assert listed - {"z_dot", "w_hat"} <= set(data) and {"z_dot", "w_hat"} <= set(
        data["observer"])


def test_the_summary_keys_listed_exist(folder):
    """Every key of the README's table of the simulate summary is in the summary (a key written
    with … stands for the keys it begins or ends with)."""
    start = README.index("| `peak_error_with_observer`")
    rows = README[start:README.index("\n\n", start)].splitlines()
    listed = [k for row in rows for k in re.findall(r"`([a-z_0-9…]+)`", row.split("|")[1])]
    assert len(listed) >= 12
    res = run(["simulate", "examples/duffing.toml", "--t-final", "0.5"], folder)
    assert res.returncode == 0
    keys = set(json.loads(res.stdout))
    for k in listed:
        if k.endswith("_…"):
            assert any(key.startswith(k[:-1]) for key in keys), k
        elif k.startswith("…_"):
            assert any(key.endswith(k[1:]) for key in keys), k
        else:
            assert k in keys, k


def test_the_discretizations_listed_are_the_registry():
    from dobc_sym.design.discrete import DISCRETIZATIONS
    row = re.search(r"--discretization ([a-z0-9\\|]+)\]", README).group(1)
    assert set(row.split("\\|")) == set(DISCRETIZATIONS)
