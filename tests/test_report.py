"""`dobc-sym report` and dobc_sym.report: Markdown, LaTeX and HTML documents of a design, safe
against hostile text, reproducible with SOURCE_DATE_EPOCH; the notebook display (#15).
The HTML page in a browser: tests/test_report_html.py."""
import dataclasses
import hashlib
import re
import shutil
import subprocess
from html.parser import HTMLParser

import pytest
import sympy as sp

import dobc_sym
from support.chain import chain_system
from conftest import EXAMPLES
from dobc_sym.cli import main
from dobc_sym.errors import OutputError
from dobc_sym.reporting import document, report_files
from dobc_sym.reporting.escape import md, tex
from dobc_sym.reporting.math import one_line, printer_for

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


# ------------------------------------------------------------------------------ Markdown

def test_markdown_shows_every_quantity_as_a_formula(duffing, duffing_md):
    text = duffing_md["r.md"].decode()
    doc, items = formula_items(duffing)
    printer = printer_for(duffing)
    blocks = re.findall(r"^\$\$(.*)\$\$$", text, flags=re.M)
    assert len(blocks) == len(items)
    for item, block in zip(items, blocks):
        assert block == one_line(printer.latex(item.expr)), item.key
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


def hostile_design(tmp_path):
    """The model file under a path and a base name made of markup; a warning, as free text
    from the derivation, made of it too."""
    folder = tmp_path / "\\input{" / "etc"
    folder.mkdir(parents=True)
    path = folder / "passwd} <script>alert(1)<!-- <math> $x$ **b** & #h.toml"  # no / in a name
    path.write_text((EXAMPLES / "duffing.toml").read_text().replace(
        "[parameters]", "[parameters]\nk_9_ = 2.0"))            # an unused parameter: a warning
    design = dobc_sym.derive(dobc_sym.load_model(path))
    assert any("k_9_" in w for w in design.warnings)
    return dataclasses.replace(design, warnings=design.warnings + (HOSTILE,)), path


def hostile_code_folder(tmp_path, design):
    code = tmp_path / "code"
    dobc_sym.generate(design, "c", out=code)
    (code / "<script>alert(2)<!--<math>\\input{x}$y$.txt").write_text("x")
    return code


def test_no_text_from_the_model_file_can_inject_html(tmp_path):
    design, path = hostile_design(tmp_path)
    page = dobc_sym.report(design, "html", code=hostile_code_folder(tmp_path, design))
    parser = _Tags()
    parser.feed(page)
    assert "script" not in parser.tags and "<!--" not in page
    assert page.count("<math") == page.count("</math>") == parser.tags.count("math")
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page          # the warning, escaped
    assert "passwd} &lt;script&gt;alert(1)&lt;!-- &lt;math&gt;" in page   # the base name
    assert "alert(2)" in page and "\\input{x}" in page            # the listed file's name
    assert str(path.parent) not in page and "/etc" not in page.replace("/etc/passwd}", "")


def test_no_text_from_the_model_file_can_inject_latex(tmp_path):
    design, path = hostile_design(tmp_path)
    dobc_sym.report(design, tmp_path / "r.tex", code=hostile_code_folder(tmp_path, design))
    text = (tmp_path / "r.tex").read_text()
    assert "\\input" not in text and "<script" not in text and "$x$" not in text
    assert tex(HOSTILE) in text and "k\\_9\\_" in text
    if PDFLATEX:                           # and the escaped text compiles
        compile_tex(tmp_path)


def test_no_text_from_the_model_file_can_inject_markdown(tmp_path):
    design, path = hostile_design(tmp_path)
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

def test_cli_writes_each_format(tmp_path, duffing_path, capsys):
    for name in ("r.md", "r.tex", "r.html"):
        assert main(["report", str(duffing_path), "-o", str(tmp_path / name)]) == 0
        assert capsys.readouterr().out == f"wrote {tmp_path / name}\n"
    assert (tmp_path / "duffing-figure.png").exists()
    assert "data:image/png;base64," in (tmp_path / "r.html").read_text()
    assert main(["report", str(duffing_path), "-o", str(tmp_path / "n.html"),
                 "--no-simulation"]) == 0
    quiet = (tmp_path / "n.html").read_text()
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
