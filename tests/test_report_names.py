"""How a report writes a model's names (issue #20 item 16): as written, except the documented
forms (README: trailing digits and parts after single underscores as subscripts, Greek letter
names as the letter).  sympy's printers read more into a name: ``k__2`` as k², ``xdot`` as ẋ."""
import re
import shutil
import subprocess

import pytest
import sympy as sp

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.reporting import names
from dobc_sym.reporting.mathml import presentation

PDFLATEX = shutil.which("pdflatex")


@pytest.fixture(scope="module")
def renamed(tmp_path_factory):
    """examples/duffing.toml with f3 named ``xdot`` and kt named ``k__2`` (as the reproducer
    of the issue, report_names_k__2_xdot.toml)."""
    text = re.sub(r"\bf3\b", "xdot", (EXAMPLES / "duffing.toml").read_text())
    text = re.sub(r"\bkt\b", "k__2", text)
    path = tmp_path_factory.mktemp("names") / "duffing_names.toml"
    path.write_text(text)
    design = dobc_sym.derive(dobc_sym.load_model(path))
    assert {"xdot", "k__2"} <= {p.name for p in design.system.parameters}
    return design


def test_the_documented_forms(tmp_path):
    # by hand, from the README's rules
    assert names.latex("x1") == "x_{1}" and names.latex("i11") == "i_{11}"
    assert names.latex("yd_1") == "yd_{1}" and names.latex("tau_u") == r"\tau_{u}"
    assert names.latex("tau1") == r"\tau_{1}" and names.latex("psi") == r"\psi"
    assert names.latex("x1_a") == "x_{1 a}" and names.latex("q1d") == "q1d"
    # and nothing else
    assert names.latex("xdot") == "xdot" and names.latex("k__2") == r"k\_\_2"
    assert names.latex("c_hat") == "c_{hat}" and names.latex("vnorm") == "vnorm"
    assert presentation(sp.Symbol("k__2")) == "<mi>k__2</mi>"
    assert presentation(sp.Symbol("psi_1")) == "<msub><mi>&#968;</mi><mi>1</mi></msub>"


def test_the_examples_names_are_shown_as_before():
    """Every name of the examples prints as sympy printed it (the reports are unchanged)."""
    seen = set()
    for path in EXAMPLES.glob("*.toml"):
        s = dobc_sym.load_model(path)
        symbols = [*s.states, *s.parameters, *getattr(s, "references", ())]
        symbols += list(getattr(s, "inputs", None) or [s.input])
        symbols += list(getattr(s, "disturbances", None) or [s.disturbance])
        seen |= {x for x in symbols if isinstance(x, sp.Symbol)}
    assert len(seen) > 20
    for x in seen:
        assert names.latex(x.name) == sp.latex(x), x
        assert presentation(x) == sp.mathml(x, printer="presentation"), x


def test_a_report_writes_xdot_and_k__2_as_written(renamed, tmp_path):
    tex = dobc_sym.report(renamed, "tex", simulation=False)
    formulas = " ".join(re.findall(r"\\\[ (.*?) \\\]", tex))   # (the text's own ẋ = f(x) stays)
    assert r"\dot{x}" not in formulas and "k^{2}" not in formulas
    assert "x_{1}^{3} xdot" in tex and r"xdot = 500000, \ k\_\_2 = 1" in tex
    assert r"\frac{k\_\_2}{m}" in tex
    page = dobc_sym.report(renamed, "html", simulation=False)
    assert "<mi>k__2</mi>" in page and "<mi>xdot</mi>" in page
    assert "<msup><mi>k</mi>" not in page and '<mover accent="true"><mi>x</mi>' not in page
    if PDFLATEX:
        (tmp_path / "r.tex").write_text(tex)
        run = subprocess.run([PDFLATEX, "-interaction=nonstopmode", "-halt-on-error", "r.tex"],
                             cwd=tmp_path, capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stdout[-2000:]
