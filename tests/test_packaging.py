"""`pip install .` (not only -e) gives a working package with its templates and console script."""
import os
import subprocess
import sys

from conftest import ROOT


def test_pip_install_dot_works(tmp_path):
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--no-build-isolation", "--target", str(target), str(ROOT)],
                   check=True, cwd=tmp_path, capture_output=True)
    code = ("import importlib.resources as r, dobc_sym, sys;"
            "t = r.files('dobc_sym.templates') / 'c';"
            "print(dobc_sym.__file__); print(sorted(p.name for p in t.iterdir()))")
    env = dict(os.environ, PYTHONPATH=str(target))
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, cwd=tmp_path, env=env).stdout.splitlines()
    assert out[0].startswith(str(target))          # the installed copy, not the source tree
    assert {"NAME_dobc.h.j2", "NAME_dobc.c.j2", "README.md.j2"} <= set(eval_list(out[1]))
    res = subprocess.run([sys.executable, "-m", "dobc_sym", "derive",
                          str(ROOT / "examples" / "duffing.toml")],
                         capture_output=True, text=True, cwd=tmp_path, env=env)
    assert res.returncode == 0 and "relative degree rho (w to h)      : 2" in res.stdout
    res = subprocess.run([sys.executable, "-m", "dobc_sym", "report", "--no-simulation",
                          str(ROOT / "examples" / "duffing.toml"), "-o", "r.html"],
                         capture_output=True, text=True, cwd=tmp_path, env=env)
    assert res.returncode == 0, res.stderr       # the report's templates are installed too
    assert "<math" in (tmp_path / "r.html").read_text()
    assert (target / "bin" / "dobc-sym").exists()
    res = subprocess.run([sys.executable, str(target / "bin" / "dobc-sym"), "derive",  # its entry
                          str(ROOT / "examples" / "duffing.toml")],
                         capture_output=True, text=True, cwd=tmp_path, env=env)
    assert res.returncode == 0 and "relative degree rho (w to h)      : 2" in res.stdout
    res = subprocess.run([sys.executable, "-m", "dobc_sym", "generate",
                          str(ROOT / "examples" / "duffing.toml"), "--target", "fmu",
                          "--source-only", "--out", str(tmp_path / "fmu")],
                         capture_output=True, text=True, cwd=tmp_path, env=env)
    assert res.returncode == 0, res.stderr       # templates/fmu came with the package
    assert (tmp_path / "fmu" / "duffing.fmu").is_file()


def eval_list(text):
    import ast
    return ast.literal_eval(text)


def test_public_names_are_not_shadowed_by_submodules():
    """Importing a submodule must not turn a public function into a module (#13 item 1)."""
    import importlib
    import pkgutil

    import dobc_sym
    for info in pkgutil.walk_packages(dobc_sym.__path__, "dobc_sym."):
        if info.name.endswith("__main__"):
            continue
        importlib.import_module(info.name)
    for name in dobc_sym.__all__:
        value = getattr(dobc_sym, name)
        assert not isinstance(value, type(dobc_sym)), f"dobc_sym.{name} is a module"
    assert callable(dobc_sym.simulate) and callable(dobc_sym.simulate_sampled)


def test_the_license_is_an_spdx_string_setuptools_takes_without_a_warning():
    """#20 item 15: `project.license` as a TOML table is deprecated (setuptools warns)."""
    import tomllib
    import warnings

    from setuptools.config.pyprojecttoml import apply_configuration
    from setuptools.dist import Distribution
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert meta["project"]["license"] == "MIT"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        apply_configuration(Distribution(), ROOT / "pyproject.toml")


def test_make_demo_installs_only_what_it_needs():
    """#20 item 15: the demo needs matplotlib (its figure), not the test extras."""
    import shutil

    import pytest
    if shutil.which("make") is None:
        pytest.skip("make is not installed")

    def installs(target):
        out = subprocess.run(["make", "-n", "-B", target], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout
        return [line for line in out.splitlines() if "pip install" in line and '".[' in line]
    assert installs("demo") == ['.venv/bin/python -m pip install --quiet ".[plot]"']
    assert installs("test") == ['.venv/bin/python -m pip install --quiet ".[test,plot,control]"']


def test_make_reinstalls_when_a_source_or_template_changes(tmp_path):
    """#20 item 2: the venv's install is a copy (not editable): its stamp was older than a changed
    source without make noticing, and `.venv/bin/dobc-sym` ran the old code."""
    import shutil
    import time

    import pytest
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    for name in ("Makefile", "pyproject.toml"):
        shutil.copy(ROOT / name, tmp_path / name)
    for name in ("dobc_sym", "templates"):
        shutil.copytree(ROOT / name, tmp_path / name,
                        ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / ".venv" / "bin").mkdir(parents=True)
    stamp = tmp_path / ".venv" / ".installed-test"
    for path in (tmp_path / ".venv" / "bin" / "python", stamp):
        path.touch()
    past, now = time.time() - 100, time.time()
    for path in tmp_path.rglob("*"):
        os.utime(path, (past, past))
    os.utime(stamp, (now, now))

    def up_to_date():
        return subprocess.run(["make", "-q", ".venv/.installed-test"], cwd=tmp_path,
                              capture_output=True).returncode == 0
    assert up_to_date()
    (tmp_path / "dobc_sym" / "__pycache__").mkdir()     # bytecode is not a source
    (tmp_path / "dobc_sym" / "__pycache__" / "cli.cpython-311.pyc").touch()
    assert up_to_date()
    for changed in (tmp_path / "dobc_sym" / "design" / "observer.py",
                    tmp_path / "templates" / "report" / "report.css"):
        os.utime(changed, (now + 10, now + 10))
        assert not up_to_date(), changed
        os.utime(changed, (past, past))


def test_every_template_is_package_data():
    """Each file under templates/ is matched by a package-data glob of pyproject.toml, so `pip
    install .` ships it (the exosystem header and README once lived in templates/c/exo/, which
    the glob c/*.j2 does not reach: an installed package could not render an exosystem's C)."""
    import tomllib
    globs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"]["dobc_sym.templates"]
    root = ROOT / "templates"
    shipped = {p for g in globs for p in root.glob(g)}
    files = {p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts}
    assert files and files <= shipped, sorted(str(p.relative_to(root)) for p in files - shipped)
