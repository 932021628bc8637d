"""`dobc-sym report` and dobc_sym.report: Markdown, LaTeX and HTML documents of a design, safe
against hostile text, reproducible with SOURCE_DATE_EPOCH; the notebook display (#15).
The HTML page in a browser: tests/test_report_html.py."""
import dataclasses
import hashlib
import io
import math
import re
import shutil
import subprocess
from html.parser import HTMLParser

import pytest
import sympy as sp

import dobc_sym
from support.chain import chain_system
from support.chromium import Browser, binary
from conftest import EXAMPLES
from dobc_sym.cli import main
from dobc_sym.errors import OutputError
from dobc_sym.reporting import document, report_files
from dobc_sym.reporting.escape import md, tex
from dobc_sym.reporting.math import one_line, printer_for

#: the shapes a test runs over: Duffing and a vector model
SHAPES = ("scalar", "vector")

HOSTILE = r"<script>alert(1)</script> \input{/etc/passwd} </math> **b** $x$ [l](u) & #h _i_"


@pytest.fixture(autouse=True)
def fixed_date(monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")  # 2023-11-14


@pytest.fixture(scope="module")
def duffing():
    return dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))


@pytest.fixture(scope="module")
def duffing_md(duffing):
    with pytest.MonkeyPatch.context() as mp:   # before the function-scoped fixed_date
        mp.setenv("SOURCE_DATE_EPOCH", "1700000000")
        return report_files(duffing, "md", name="r.md")


def formula_items(design, simulation=True):
    doc = document.build(design, version=dobc_sym.__version__, simulation=simulation)
    return doc, [i for s in doc.sections for i in s.items if i.expr is not None]


def markdown_formulas(design, text: str) -> list:
    """``design``'s formula items, after checking that the Markdown ``text`` shows each of them,
    in order, as one $$ block of its LaTeX."""
    _doc, items = formula_items(design)
    printer = printer_for(design)
    blocks = re.findall(r"^\$\$(.*)\$\$$", text, flags=re.M)
    assert len(blocks) == len(items)
    for item, block in zip(items, blocks):
        assert block == one_line(printer.latex(item.expr)), item.key
    return items


# ------------------------------------------------------------------------------ Markdown

def test_markdown_shows_every_quantity_as_a_formula(duffing, duffing_md):
    text = duffing_md["r.md"].decode()
    items = markdown_formulas(duffing, text)
    keys = {i.key for i in items}
    assert {"relative_degree", "output_derivative", "n", "n0", "p0", "p", "l", "z_dot", "w_hat",
            "g0", "beta", "alpha", "control", "estimation_error_bound", "max_step.euler",
            "max_step.rk4", "f", "g1", "g2", "h"} <= keys
    # no sympy strings where a formula is meant: ż, u and the powers are LaTeX
    assert "**3" not in text and "w_hat" not in text and "p0*" not in text
    assert r"\frac{m \left(- k_{0} x_{2}" in text and r"\hat{w}" in text
    # and the paper's numbers are there
    assert r"$$\frac{4}{5}$$" in text and "$$0.4$$" in text      # bound (7), max Euler step
    assert "duffing-figure.png" in text and duffing_md["duffing-figure.png"][:4] == b"\x89PNG"


def test_report_states_where_it_comes_from(duffing, duffing_md):
    text = duffing_md["r.md"].decode()
    sha = hashlib.sha256((EXAMPLES / "duffing.toml").read_bytes()).hexdigest()
    assert duffing.system.source_sha256 == sha and sha in text
    assert "**model file:** duffing.toml" in text and str(EXAMPLES) not in text  # not the path
    assert f"**dobc-sym:** {md(dobc_sym.__version__)}" in text
    assert "2023-11-14" in text and "SOURCE\\_DATE\\_EPOCH" in text


def test_the_report_is_reproducible_and_does_not_depend_on_the_path(tmp_path, duffing):
    other = tmp_path / "elsewhere"
    other.mkdir()
    shutil.copy(EXAMPLES / "duffing.toml", other / "duffing.toml")
    moved = dobc_sym.derive(dobc_sym.load_model(other / "duffing.toml"))
    for fmt in ("md", "tex", "html"):
        a = dobc_sym.report(duffing, fmt, simulation=False)
        assert a == dobc_sym.report(moved, fmt, simulation=False) == \
            dobc_sym.report(duffing, fmt, simulation=False)


# ------------------------------------------------------------------------------ LaTeX

def test_tex_source_holds_every_quantity(duffing):
    text = dobc_sym.report(duffing, "tex")
    _, items = formula_items(duffing)
    printer = printer_for(duffing)
    for item in items:
        assert f"\\[ {one_line(printer.latex(item.expr))} \\]" in text, item.key
    assert text.startswith("% DOBC design") and text.rstrip().endswith(r"\end{document}")
    # as wide as the line, and no taller than 0.8 of the page: every panel on the page
    assert (r"\includegraphics[width=\linewidth,height=0.8\textheight,keepaspectratio]"
            r"{duffing-figure.png}") in text


PDFLATEX = shutil.which("pdflatex") or shutil.which("lualatex")


def compile_tex(folder, name="r.tex"):
    res = subprocess.run([PDFLATEX, "-interaction=nonstopmode", "-halt-on-error",
                          "-no-shell-escape", name], cwd=folder, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stdout[-3000:]
    return (folder / name).with_suffix(".pdf").read_bytes()


@pytest.mark.skipif(PDFLATEX is None, reason="no pdflatex or lualatex installed (make tools "
                    "installs texlive-latex-base where it can)")
def test_tex_compiles(tmp_path, duffing):
    dobc_sym.report(duffing, tmp_path / "r.tex")
    assert (tmp_path / "duffing-figure.png").exists()
    assert compile_tex(tmp_path)[:5] == b"%PDF-"


# ------------------------------------------------------------------------------ hostile text

class _Tags(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)


def _hostile_text(shape: str) -> str:
    """The model of each shape with an unused name k_9_ (a warning): Duffing with an unused
    parameter; a vector model (3 inputs, 2 disturbances, a constant D: no certification to wait
    for) with an unused definition."""
    if shape == "scalar":
        return (EXAMPLES / "duffing.toml").read_text().replace(
            "[parameters]", "[parameters]\nk_9_ = 2.0")
    return 'name = "three"' + MISMATCHED.replace(
        "[dynamics]", '[definitions]\nk_9_ = "2*x1"\n[dynamics]')


def hostile_design(tmp_path, shape: str = "scalar"):
    """The model file under a path and a base name made of markup (the only free text a model
    file carries into a report: its names are identifiers, its comments are not read); a
    warning, as free text from the derivation, made of it too."""
    folder = tmp_path / "\\input{" / "etc"
    folder.mkdir(parents=True)
    path = folder / "passwd} <script>alert(1)<!-- <math> $x$ **b** & #h.toml"  # no / in a name
    path.write_text(_hostile_text(shape))
    design = dobc_sym.derive(dobc_sym.load_model(path))
    assert any("k_9_" in w for w in design.warnings)
    return dataclasses.replace(design, warnings=design.warnings + (HOSTILE,)), path


def hostile_code_folder(tmp_path, design):
    code = tmp_path / "code"
    dobc_sym.generate(design, "c", out=code)
    (code / "<script>alert(2)<!--<math>\\input{x}$y$.txt").write_text("x")
    return code


@pytest.mark.parametrize("shape", SHAPES)
def test_no_text_from_the_model_file_can_inject_html(tmp_path, shape):
    design, path = hostile_design(tmp_path, shape)
    page = dobc_sym.report(design, "html", code=hostile_code_folder(tmp_path, design))
    parser = _Tags()
    parser.feed(page)
    assert "script" not in parser.tags and "<!--" not in page
    assert page.count("<math") == page.count("</math>") == parser.tags.count("math")
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page          # the warning, escaped
    assert "passwd} &lt;script&gt;alert(1)&lt;!-- &lt;math&gt;" in page   # the base name
    assert "alert(2)" in page and "\\input{x}" in page            # the listed file's name
    assert str(path.parent) not in page and "/etc" not in page.replace("/etc/passwd}", "")


@pytest.mark.parametrize("shape", SHAPES)
def test_no_text_from_the_model_file_can_inject_latex(tmp_path, shape):
    design, path = hostile_design(tmp_path, shape)
    dobc_sym.report(design, tmp_path / "r.tex", code=hostile_code_folder(tmp_path, design))
    text = (tmp_path / "r.tex").read_text()
    assert "\\input" not in text and "<script" not in text and "$x$" not in text
    assert tex(HOSTILE) in text and "k\\_9\\_" in text
    if PDFLATEX:                           # and the escaped text compiles
        compile_tex(tmp_path)


@pytest.mark.parametrize("shape", SHAPES)
def test_no_text_from_the_model_file_can_inject_markdown(tmp_path, shape):
    design, path = hostile_design(tmp_path, shape)
    text = report_files(design, "md", code=hostile_code_folder(tmp_path, design),
                        name="r.md")["r.md"].decode()
    for raw in ("<script", "</math>", "\\input{", "**b**", "$x$", "[l](u)", "<!--", "_i_"):
        assert not re.search(r"(?<!\\)" + re.escape(raw), text), raw   # only escaped
    assert md(HOSTILE) in text and "k\\_9\\_" in text
    assert "passwd\\} \\<script\\>alert(1)\\<\\!-- \\<math\\> \\$x\\$" in text


def test_escapes():
    assert md("# a\n- b") == "\\# a - b" and md("- b") == "\\- b" and md("1. x") == "1\\. x"
    assert tex("50% of $5 & ~x_1^2 {a} \\") == (
        r"50\% of \$5 \& \textasciitilde{}x\_1\textasciicircum{}2 \{a\} \textbackslash{}")
    assert tex("ρ ≤ ŵ \u2603") == r"$\rho$ $\le$ $\hat{w}$ [U+2603]"


# ------------------------------------------------------------------------------ the command

@pytest.mark.parametrize("shape, figure, words", [
    ("scalar", ["duffing-figure.png"], "data:image/png;base64,"),   # Duffing's [simulation]
    ("vector", [], "decoupling matrix D(x), 2×2"),                    # no [simulation]
])
def test_cli_writes_each_format(tmp_path, duffing_path, write_model, capsys, shape, figure,
                                words):
    model = duffing_path if shape == "scalar" else write_model(MISMATCHED, "three.toml")
    out = tmp_path / "out"
    out.mkdir()
    for name in ("r.md", "r.tex", "r.html"):
        assert main(["report", str(model), "-o", str(out / name)]) == 0
        assert capsys.readouterr().out == f"wrote {out / name}\n"
    assert sorted(p.name for p in out.iterdir()) == sorted(["r.html", "r.md", "r.tex", *figure])
    assert words in (out / "r.html").read_text()
    assert main(["report", str(model), "-o", str(out / "n.html"), "--no-simulation"]) == 0
    quiet = (out / "n.html").read_text()
    assert "data:image" not in quiet and "Closed-loop simulation" not in quiet


def test_cli_lists_the_generated_code(tmp_path, duffing_path):
    code = tmp_path / "c"
    assert main(["generate", str(duffing_path), "--target", "c", "--out", str(code)]) == 0
    assert main(["report", str(duffing_path), "-o", str(tmp_path / "r.md"), "--code",
                 str(code), "--no-simulation"]) == 0
    text = (tmp_path / "r.md").read_text()
    for f in ("duffing_dobc.c", "duffing_dobc.h"):
        digest = hashlib.sha256((code / f).read_bytes()).hexdigest()
        assert f"**{md(f)}**: SHA-256 {digest}" in text


def test_cli_warns_of_a_generated_file_edited_since(tmp_path, duffing_path, capsys):
    """#20 item 5: a file of --code DIR changed after dobc-sym generated it was listed with its
    new hash as if it were the generated code; the report and stderr name it (exit 0)."""
    code = tmp_path / "c"
    assert main(["generate", str(duffing_path), "--target", "c", "--out", str(code)]) == 0
    with open(code / "duffing_dobc.c", "a") as fh:
        fh.write("/* my edit */\n")
    capsys.readouterr()
    assert main(["report", str(duffing_path), "-o", str(tmp_path / "r.md"), "--code",
                 str(code), "--no-simulation"]) == 0
    err = capsys.readouterr().err
    warned = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(warned) == 1 and "duffing_dobc.c edited since dobc-sym generated it" in warned[0]
    text = (tmp_path / "r.md").read_text()
    edited = hashlib.sha256((code / "duffing_dobc.c").read_bytes()).hexdigest()
    line = next(li for li in text.splitlines() if f"SHA-256 {edited}" in li)
    assert "edited since dobc-sym generated it" in line
    header = next(li for li in text.splitlines() if md("duffing_dobc.h") + "**" in li)
    assert "edited" not in header          # the untouched files are listed as before


def test_cli_refuses_a_bad_output_before_the_work(tmp_path, duffing_path, capsys):
    assert main(["report", str(duffing_path), "-o", str(tmp_path / "r.pdf")]) == 2
    assert "must end in .md, .tex, .html" in capsys.readouterr().err
    assert main(["report", str(duffing_path), "-o", str(tmp_path / "no" / "r.md")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["report", str(duffing_path), "-o", str(tmp_path / "r.md"), "--code",
                 str(tmp_path / "none")]) == 2
    assert list(tmp_path.iterdir()) == []


def test_api_formats_and_errors(duffing):
    html = dobc_sym.report(duffing, "html", simulation=False)
    assert html.startswith("<!DOCTYPE html>") and "<script" not in html
    with pytest.raises(OutputError, match="unknown report format"):
        report_files(duffing, "pdf")
    with pytest.raises(OutputError, match="must end in"):
        dobc_sym.report(duffing, "r.pdf")


# ------------------------------------------------------------------------------ large designs

def test_a_large_design_is_shown_over_common_subexpressions():
    design = dobc_sym.derive(chain_system(9))
    page = dobc_sym.report(design, "html")
    assert len(page) < 2_000_000            # the expressions in full are ~2 million operations
    assert "common subexpressions" in page and "<msub><mi>&#963;</mi><mn>1</mn></msub>" in page
    small = dobc_sym.report(dobc_sym.derive(chain_system(3)), "md")
    assert "common subexpressions" not in small and "\\sigma" not in small


# ------------------------------------------------------------------------------ notebooks

def test_notebook_display(duffing):
    assert repr(duffing) == "Derivation(name='duffing', rho=2, n0=1, p0=5, matched=True)"
    html = duffing._repr_html_()
    assert html.count("<math") == 13 and "<script" not in html
    latex = duffing._repr_latex_()
    assert latex.startswith("$$\\begin{aligned}\\rho &= 2") and r"\hat{w}" in latex
    s = duffing.system
    assert len(repr(s)) < 120 and s._repr_html_().count("<math") == 5 + len(s.parameters)
    assert sp.latex(sp.Matrix(s.f)) in s._repr_latex_()
    big = dobc_sym.derive(chain_system(10))
    assert len(big._repr_html_()) < 20_000 and "operations" in big._repr_latex_()


# --- the listed code is the design's; small things (#20 items 4, 7, 15) -----------------------

def test_code_of_another_model_is_refused(tmp_path, capsys):
    code = tmp_path / "gen"
    assert main(["generate", str(EXAMPLES / "maglev.toml"), "--target", "c", "--out",
                 str(code)]) == 0
    capsys.readouterr()
    out = tmp_path / "r.md"
    assert main(["report", str(EXAMPLES / "duffing.toml"), "-o", str(out), "--code", str(code),
                 "--no-simulation"]) == 2
    err = capsys.readouterr().err
    maglev = hashlib.sha256((EXAMPLES / "maglev.toml").read_bytes()).hexdigest()
    duffing = hashlib.sha256((EXAMPLES / "duffing.toml").read_bytes()).hexdigest()
    assert err.count("\n") == 1 and "maglev.toml" in err and "duffing.toml" in err
    assert maglev in err and duffing in err
    assert not out.exists()
    design = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))
    with pytest.raises(OutputError, match="generated from the model maglev.toml"):
        dobc_sym.report(design, "md", code=code)


def test_code_of_an_edited_model_is_refused(tmp_path, capsys):
    model = tmp_path / "duffing.toml"
    model.write_bytes((EXAMPLES / "duffing.toml").read_bytes())
    code = tmp_path / "gen"
    assert main(["generate", str(model), "--target", "c", "--out", str(code)]) == 0
    model.write_text(model.read_text().replace("c = 5", "c = 6"))   # same name, other content
    assert main(["report", str(model), "-o", str(tmp_path / "r.md"), "--code", str(code),
                 "--no-simulation"]) == 2
    assert "was generated from the model duffing.toml" in capsys.readouterr().err


def test_a_folder_dobc_sym_did_not_generate_is_not_listed(tmp_path, capsys):
    code = tmp_path / "mine"
    code.mkdir()
    (code / "a.c").write_text("x")
    assert main(["report", str(EXAMPLES / "duffing.toml"), "-o", str(tmp_path / "r.md"),
                 "--code", str(code), "--no-simulation"]) == 2
    assert "not a folder dobc-sym generated" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


def test_report_to_a_file_returns_its_path(tmp_path, duffing):
    path = tmp_path / "x.md"
    assert dobc_sym.report(duffing, path, simulation=False) == path and path.exists()


@pytest.mark.parametrize("epoch", ["99999999999999999", "-99999999999999999"])
def test_a_huge_source_date_epoch_is_a_one_line_error(tmp_path, capsys, monkeypatch, epoch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", epoch)
    assert main(["report", str(EXAMPLES / "duffing.toml"), "-o", str(tmp_path / "r.md"),
                 "--no-simulation"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "SOURCE_DATE_EPOCH" in err
    assert list(tmp_path.iterdir()) == []


def _png_of_another_program():
    """A real PNG a user made with matplotlib (its own Software chunk), not dobc-sym's figure."""
    import io

    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    fig = Figure(figsize=(1, 1))
    fig.subplots().plot([0, 1])
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


@pytest.mark.parametrize("mine", [b"mine\n", "matplotlib"])
def test_report_never_replaces_a_figure_the_user_wrote(tmp_path, capsys, mine):
    """#20 item 3: the figure beside a .md is not a name the user gave; a file of that name that
    dobc-sym did not write is refused (one line, exit 2) and nothing is written."""
    mine = _png_of_another_program() if mine == "matplotlib" else mine
    (tmp_path / "duffing-figure.png").write_bytes(mine)
    assert main(["report", str(EXAMPLES / "duffing.toml"), "-o", str(tmp_path / "r.md")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "duffing-figure.png" in err and "did not write" in err
    assert (tmp_path / "duffing-figure.png").read_bytes() == mine
    assert sorted(p.name for p in tmp_path.iterdir()) == ["duffing-figure.png"]


def test_report_replaces_the_figure_it_wrote(tmp_path, capsys):
    """A figure dobc-sym wrote (its PNG carries dobc-sym's Software chunk) is replaced by the
    next run, also when the figure changed (another end time)."""
    model = tmp_path / "m.toml"
    model.write_text((EXAMPLES / "duffing.toml").read_text())
    out = tmp_path / "out"
    out.mkdir()
    assert main(["report", str(model), "-o", str(out / "r.md")]) == 0
    first = (out / "duffing-figure.png").read_bytes()
    assert b"tEXtSoftware\0dobc-sym" in first[:200]
    text = model.read_text()
    assert "t_final" in text
    model.write_text(re.sub(r"t_final\s*=\s*[0-9.]+", "t_final = 3.0", text))
    assert main(["report", str(model), "-o", str(out / "r.md")]) == 0, capsys.readouterr().err
    assert (out / "duffing-figure.png").read_bytes() != first


# =============================================================================== vector models
# The report and the notebook display of a vector model (#14), its numbers checked against the
# hand results of the two-link arm (tests/test_derivation.py has their derivation): with
# P0 = 20 I and D = M(q2)⁻¹, λ0 = 20/max λ_max(M) = 20/((3 + sqrt(74/9))/2) = 6.8172..., the
# fastest rate ν = 20/min λ_min(M) = 20·λ_max(M(0))/det M(0) with det M(0) = 5/9 − 1/9 − 1/4 =
# 7/36, so ν = 20·2.93374/(7/36) = 301.75..., the bound wd/λ0 = 2/λ0 and Euler's limit 2λ0/ν².

ARM = EXAMPLES / "arm2_torques.toml"
LAMBDA0 = 20 / ((3 + math.sqrt(74 / 9)) / 2)                     # 6.8172
NU = 20 * ((3 + math.sqrt(74 / 9)) / 2) / (7 / 36)                # 301.75


#: the arm with computed torque: poles -8, -8 for each joint (tests/test_derivation.py checks α)
CONTROLLER = ('[controller]\nkind = "feedback_linearization"\npoles = [[-8, -8], [-8, -8]]\n'
              'references = ["yd_1", "yd_2", "yd_1_ddot"]\n\n')


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    path = tmp_path_factory.mktemp("arm") / "arm2_torques.toml"
    path.write_text(ARM.read_text().replace("[domain]", CONTROLLER + "[domain]"))
    return dobc_sym.derive(dobc_sym.load_model(path))


@pytest.fixture(scope="module")
def arm_md(arm):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOURCE_DATE_EPOCH", "1700000000")
        return report_files(arm, "md", name="r.md")["r.md"].decode()


def number_after(text: str, words: str) -> float:
    """The number in '= 6.78348' following ``words`` (escaped Markdown: '\\= 6.78348')."""
    m = re.search(re.escape(words) + r".*?\\?= ([0-9.e+-]+)", text, flags=re.S)
    assert m, words
    return float(m.group(1))


# ------------------------------------------------------------------------------ Markdown

def test_markdown_shows_every_quantity_of_the_vector_design(arm, arm_md):
    text = arm_md
    items = markdown_formulas(arm, text)
    keys = {i.key for i in items}
    assert {"states", "inputs", "disturbances", "f", "g1", "g2", "h", "parameters", "domain",
            "definition.det", "definition.i22", "relative_degree[0]", "relative_degree[1]",
            "output_derivative[0]", "output_derivative[1]", "n", "p0", "lambda0", "rate_max",
            "p", "l", "z_dot", "w_hat", "estimation_error_bound", "g0", "beta",
            "input_relative_degree[0]", "input_gain", "coefficients[1]", "alpha", "control",
            "max_step.euler"} <= keys
    by_key = {i.key: i for i in items}
    assert by_key["g1"].expr.shape == (4, 2) and by_key["g2"].expr.shape == (4, 2)
    assert by_key["l"].expr.shape == (2, 4) and by_key["n"].expr.shape == (2, 2)
    assert by_key["p0"].expr == 20 * sp.eye(2) and by_key["beta"].expr == -sp.eye(2)
    assert [by_key[f"relative_degree[{j}]"].expr for j in (0, 1)] == [2, 2]
    # P0's entries and the estimates as the paper writes them, not sympy's names
    assert r"p_{0,11} q1d + p_{0,12} q2d + z_{1}" in text and "p0_11" not in text.replace(
        "p0\\_11", "")
    assert "w_hat" not in text and "**3" not in text
    assert "given in the model file (\\[observer\\] P0)" in text
    assert "holds: G0 solves g1·G0 = g2 exactly" in text
    # computed torque: A = M⁻¹ (= D here), certified non-singular; u = α − ŵ
    assert by_key["input_gain"].expr == arm.n.xreplace({}) or sp.simplify(
        by_key["input_gain"].expr - arm.n) == sp.zeros(2, 2)
    assert "certified: \\|det A(x)\\| \\>= 2.25 over q2" in text
    assert ("feedback linearisation (computed torque for a robot arm) with the poles -8, -8 "
            "(output 1); -8, -8 (output 2)") in text
    assert "**references**: yd\\_1, yd\\_2, yd\\_1\\_ddot" in text
    assert by_key["coefficients[0]"].expr == sp.Matrix([[64, 16]])
    control = by_key["control"].expr
    w1, w2 = arm.w_hat_symbol
    assert control.shape == (2, 1) and sp.expand(control - sp.Matrix(arm.alpha)) == \
        sp.Matrix([-w1, -w2])
    assert r"\hat{d_{1}}" in text and r"\hat{d_{2}}" in text
    assert "**zero dynamics**: none: Σ r\\_j = n" in text


def test_the_numbers_are_the_hand_results(arm, arm_md):
    lam0 = number_after(arm_md, "**λ0 ≤ min over the domain")
    assert lam0 <= LAMBDA0 and lam0 == pytest.approx(LAMBDA0, rel=0.01)
    nu = number_after(arm_md, "**ν ≥ max over the domain")
    assert nu >= NU * (1 - 1e-6) and nu == pytest.approx(NU, rel=0.01)
    bound = number_after(arm_md, "**bound on ‖w − ŵ‖₂: wd/λ0**")
    assert bound == pytest.approx(2 / LAMBDA0, rel=0.01)
    assert "certified by branch and bound" in arm_md and "q2 in \\[-3.2, 3.2\\]" in arm_md
    step = float(re.search(r"\*\*largest dt, forward Euler\*\*\n\n\$\$([0-9.e-]+)\$\$",
                           arm_md).group(1))
    assert step == pytest.approx(2 * LAMBDA0 / NU ** 2, rel=0.02)
    # D = M(q2)⁻¹ as a formula: at q2 = 0, M = [[8/3, 5/6], [5/6, 1/3]]
    q2 = sp.Symbol("q2", real=True)
    D0 = arm.n.xreplace({q2: 0, **arm.system.parameter_values})
    M0 = sp.Matrix([[sp.Rational(8, 3), sp.Rational(5, 6)], [sp.Rational(5, 6),
                                                             sp.Rational(1, 3)]])
    assert all(abs(float(e)) < 1e-12 for e in (D0 * M0 - sp.eye(2)))


def test_bandwidth_designed_p0_names_the_nominal_point(write_model, tmp_path):
    text = ARM.read_text().replace("P0 = [[20.0, 0.0], [0.0, 20.0]]", "bandwidth = 10.0") \
        .replace("q2 = [-3.2, 3.2]", "q2 = [-1.0, 1.0]")
    design = dobc_sym.derive(dobc_sym.load_model(write_model(text, "bw.toml")))
    page = dobc_sym.report(design, "md", simulation=False)
    assert ("designed: P0 = λ·D(x̄)⁻¹ with the bandwidth λ = 10 1/s at the nominal point x̄: "
            "q1 = 0, q2 = 0, q1d = 0, q2d = 0 (the domain's centre)") in page
    assert "the bandwidth that designed P0 is 10 1/s" in page
    dobc_sym.report(design, tmp_path / "r.tex", simulation=False)
    source = (tmp_path / "r.tex").read_text()
    assert r"D($\bar{x}$)$^{-}$$^{1}$" in source and "[U+" not in source
    if PDFLATEX:
        assert compile_tex(tmp_path)[:5] == b"%PDF-"


MISMATCHED = """
states = ["x1", "x2", "x3", "x4"]
inputs = ["u1", "u2", "u3"]
disturbances = ["w1", "w2"]
[dynamics]
f = ["x2", "-x1", "x4", "-x3"]
g1 = [["0", "0", "0"], ["1", "0", "1"], ["0", "0", "0"], ["0", "1", "0"]]
g2 = [["1", "0"], ["0", "0"], ["0", "0"], ["0", "1"]]
h = ["x1", "x3"]
[observer]
P0 = [[4.0, 0.0], [0.0, 2.0]]
"""


def test_a_mismatched_model_says_why(write_model, tmp_path):
    # 3 inputs, 2 disturbances; w1 enters ẋ1, where no input does: no G0, no β
    design = dobc_sym.derive(dobc_sym.load_model(write_model(MISMATCHED)))
    text = dobc_sym.report(design, "md", simulation=False)
    assert "(eq. 11): does not hold: g1·G0 = g2 has no solution" in text
    assert "**β(x)**: none: not matched (g1·G0 = g2 has no solution" in text
    assert "matching condition g1·G0 = g2, G0 3×2" in text and "**G0(x)**" not in text
    assert "relative degree ρ\\_1 from w to h\\_1** (Assumption 1)\n\n$$1$$" in text
    assert "exact: P0·D does not depend on the state" in text and "\\= 2 1/s" in text
    assert "no \\[controller\\]: the observer only" in text and "zero dynamics" not in text
    assert "Closed-loop simulation" not in text


SIMULATED = EXAMPLES / "arm2_computed_torque.toml"


@pytest.fixture(scope="module")
def simulated():
    return dobc_sym.derive(dobc_sym.load_model(SIMULATED))


def test_the_simulation_of_a_vector_model_and_its_figure(simulated, tmp_path):
    # the example's step of 2 N m on joint 1 at t = 1 s and ramp of 0.5 N m/s on joint 2 from 4
    # to 6 s, against computed torque with β = −I: both outputs end at their set points
    files = report_files(simulated, "md", name="s.md")
    assert list(files) == ["s.md", "arm2-computed-torque-figure.png"]
    assert files["arm2-computed-torque-figure.png"][:4] == b"\x89PNG"
    text = files["s.md"].decode()
    section = text[text.index("## Closed-loop simulation"):text.index("## Warnings")]
    assert "**disturbance d1(t)**: piecewise linear through (t, d1) = (0, 0), (1, 0), " \
        "(1.001, 2)" in section
    assert "**disturbance d2(t)**: piecewise linear" in section
    final = re.search(r"final \\\|h\\_j\(x\) − reference\\_j\\\| with the observer\*\*: "
                      r"\(([0-9.e+-]+), ([0-9.e+-]+)\)", section)
    assert final and max(float(final.group(1)), float(final.group(2))) < 1e-6
    settle = number_after(section.replace("**: ", "**= "), "estimation settle time 5/λ0")
    assert settle == pytest.approx(5 / float(simulated.lambda0), rel=1e-6)
    assert "Each disturbance and its estimate; each output's error" in section
    page = dobc_sym.report(simulated, "html")
    assert page.count("data:image/png;base64,") == 1
    dobc_sym.report(simulated, tmp_path / "s.tex")
    assert (tmp_path / "arm2-computed-torque-figure.png").exists()
    assert (r"\includegraphics[width=\linewidth,height=0.8\textheight,keepaspectratio]"
            r"{arm2-computed-torque-figure.png}") in (tmp_path / "s.tex").read_text()
    if PDFLATEX:
        assert compile_tex(tmp_path, "s.tex")[:5] == b"%PDF-"


def test_a_large_vector_design_is_shown_over_common_subexpressions(arm):
    doc = document.build(arm, version="x", simulation=False, limit=20)
    assert doc.subexpressions and "common subexpressions" in doc.notes[0]
    shown = {i.key: i.expr for s in doc.sections for i in s.items}
    assert shown["z_dot"].shape == (2, 1) and shown["l"].shape == (2, 4)
    sigma = {s for s, _ in doc.subexpressions}
    assert shown["z_dot"].free_symbols & sigma
    # substituting the subexpressions back gives ż (the last first: they nest)
    full = shown["z_dot"]
    for s, e in reversed(doc.subexpressions):
        full = full.xreplace({s: e})
    assert sp.simplify(full - sp.Matrix(arm.z_dot)) == sp.zeros(2, 1)
    page = dobc_sym.report(arm, "html", limit=20)
    assert "<msub><mi>&#963;</mi><mn>1</mn></msub>" in page


# ------------------------------------------------------------------------------ LaTeX

def test_tex_holds_every_quantity_and_compiles(arm, tmp_path):
    dobc_sym.report(arm, tmp_path / "r.tex")
    text = (tmp_path / "r.tex").read_text()
    _, items = formula_items(arm)
    printer = printer_for(arm)
    # f (42.8 em by pdflatex, of a 44.7 em line: within the width estimate's margin), ż
    # (180 em), α (109 em) and u (111 em) are set entry by entry over several lines; every other
    # formula as it always was
    wide = {"f", "z_dot", "alpha", "control"}
    for item in items:
        one = f"\\[ {one_line(printer.latex(item.expr))} \\]"
        assert (one in text) == (item.key not in wide), item.key
    assert text.count("\\begin{align*}") == len(wide) and "\\text{(4)}\\quad & " in text
    assert "[U+" not in text and "includegraphics" not in text
    assert r"$\lambda$0 $\le$ min over the domain of $\lambda$\_min($\frac{1}{2}$(P0" in text
    assert list(tmp_path.iterdir()) == [tmp_path / "r.tex"]
    if PDFLATEX:
        assert compile_tex(tmp_path)[:5] == b"%PDF-"
        assert "Overfull" not in (tmp_path / "r.log").read_text()


# ------------------------------------------------------------------------------ notebooks

def test_notebook_display_of_a_vector_system_and_design(arm):
    from dobc_sym.reporting import display
    s = arm.system
    html = s._repr_html_()
    assert "u = (tau1, tau2), w = (d1, d2)" in html and "<script" not in html
    assert html.count("<math") == 7 + len(s.parameters)
    latex = s._repr_latex_()
    assert latex.startswith("$$\\begin{aligned}x &= ") and sp.latex(s.g1) in latex
    page = display.derivation_html(arm)
    assert page.count("<math") == 12 and len(page) < 60_000
    for name in ("ρ (per output)", "D(x)", "P0", "λ0", "ν ≥ max ‖P0 D‖₂", "ŵ = z + p", "G0",
                 "u = α + βŵ", "bound on ‖w − ŵ‖₂"):
        assert f"<th>{name}</th>" in page, name
    assert "certified over the domain" in page
    tex_ = display.derivation_latex(arm)
    assert tex_.startswith(r"$$\begin{aligned}\rho &= \left[\begin{matrix}2 & 2\end{matrix}")
    assert "p_{0,11}" in tex_ and r"\|w - \hat w\|_2 \le" in tex_ and r"\hat{d_{2}}" in tex_
    # the estimates in a control law are each disturbance with a hat
    printer = printer_for(arm)
    assert printer.latex(arm.w_hat_symbol) == sp.latex(sp.Matrix(
        [sp.Symbol("DOBCa"), sp.Symbol("DOBCb")])).replace("DOBCa", r"\hat{d_{1}}").replace(
        "DOBCb", r"\hat{d_{2}}")
    assert '<mover accent="true"><msub><mi>d</mi><mi>2</mi></msub><mo>^</mo></mover>' in \
        printer.mathml(arm.w_hat_symbol[1])


# ------------------------------------------------------------------------------ in Chromium

chromium = pytest.mark.skipif(binary() is None, reason="chromium is not installed (make tools "
                              "installs Debian's chromium where it can)")


@pytest.fixture(scope="module")
def shown(tmp_path_factory, simulated):
    """The computed-torque arm's page, with its simulation figure, at 400 and 1200 px."""
    path = tmp_path_factory.mktemp("vhtml") / "arm.html"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOURCE_DATE_EPOCH", "1700000000")
        dobc_sym.report(simulated, path)
    with Browser() as b:
        return {w: b.open(path.as_uri(), w) for w in (400, 1200)}


@chromium
@pytest.mark.parametrize("width", [400, 1200])
def test_the_page_in_chromium(shown, simulated, width):
    s = shown[width]
    assert s["console"] == [] and s["requests"] == [] and s["scripts"] == 0
    layout = s["layout"]
    assert layout["cssLayoutViewport"]["clientWidth"] == width == s["clientWidth"]
    assert layout["cssContentSize"]["width"] <= width and s["scrollWidth"] <= width
    assert s["wider"] == []
    _, items = formula_items(simulated)
    assert s["math"] == len(items) and s["mathDisplay"] == ["block math"]
    has_math = dict(s["keys"])
    for key in ("g1", "g2", "n", "p0", "lambda0", "rate_max", "p", "l", "z_dot", "w_hat",
                "g0", "beta", "input_gain", "alpha", "control", "estimation_error_bound",
                "max_step.euler"):
        assert has_math[key], key
    for words in ("decoupling matrix D(x), 2×2", "λ0 ≤ min over the domain of λ_min",
                  "bound on ‖w − ŵ‖₂: wd/λ0", "matching condition g1·G0 = g2, G0 2×2",
                  "largest dt, forward Euler", "Closed-loop simulation",
                  "Each disturbance and its estimate"):
        assert words in s["text"], words
    lam0 = float(re.search(r"= ([0-9.]+) 1/s, certified", s["text"]).group(1))
    assert lam0 == pytest.approx(LAMBDA0, rel=0.01)
    from PIL import Image
    image = Image.open(io.BytesIO(s["png"])).convert("RGB")
    colours = image.getcolors(maxcolors=1 << 20)
    assert len(colours) > 50 and max(colours)[0] < 0.97 * width * 900
    assert s["pdf"][:5] == b"%PDF-"


def test_a_given_vector_alpha_is_shown_with_its_law():
    # g1 = I, g2 = diag(1, 3): G0 = diag(1, 3), β = −G0, u = α − G0 ŵ; P0 D = diag(5, 15)
    x1, x2 = sp.symbols("x1 x2", real=True)
    system = dobc_sym.ControlAffineSystem(
        states=[x1, x2], f=[0, -x2], g1=sp.eye(2), g2=sp.diag(1, 3), h=[x1, x2],
        inputs=sp.symbols("u1 u2", real=True), disturbances=sp.symbols("w1 w2", real=True),
        p0=5, alpha=[-x1, -2 * x2], name="given")
    design = dobc_sym.derive(system)
    doc, items = formula_items(design)
    shown = {i.key: i.expr for i in items}
    assert shown["alpha_given"] == sp.Matrix([-x1, -2 * x2]) == shown["alpha"]
    w1, w2 = design.w_hat_symbol
    assert shown["control"] == sp.Matrix([-x1 - w1, -2 * x2 - 3 * w2])
    assert shown["beta"] == -sp.diag(1, 3) and "input_gain" not in shown
    text = dobc_sym.report(design, "md")
    assert "**baseline α (given), 2 entries** (eq. 8)" in text
    assert "(built in Python, no model file)" in text and "zero dynamics" not in text
    assert r"- 3 \hat{w_{2}}" in text and "\\= 5 1/s, exact" in text
