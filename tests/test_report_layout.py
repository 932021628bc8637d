"""Reports of models whose formulas are wider than the page (issue #20 item 14): a 3-DOF ship,
a three-link arm and, for the scalar track, a cart-pole (tests/data/models/).

The .tex compiles with pdflatex without an overfull line and with the whole figure (all six
panels) inside the page; the HTML page's formulas fit their box in Chromium at 1200 px; the
MathML writes the minus as U+2212 and spaces a product beside a factor that is a word.  A
formula that fits the line is printed exactly as before.

The full three-link arm (M(q) in full, D = M⁻¹ written out) cannot be derived within the default
budget (issue #24); tests/data/models/arm3.toml keeps the diagonal of M and the full gravity and
velocity coupling, which still gives formulas of 100 em and more.
"""
import re
import shutil
import subprocess
import zlib
from pathlib import Path

import pytest
import sympy as sp

import dobc_sym
from dobc_sym.reporting.layout import Layout, TEX_LINE, mathml_display, tex_display
from dobc_sym.reporting.math import Printer, printer_for

MODELS = Path(__file__).parent / "data" / "models"
PDFLATEX = shutil.which("pdflatex")


@pytest.fixture(scope="module", params=["ship3", "arm3", "cartpole"])
def design(request):
    return dobc_sym.derive(dobc_sym.load_model(MODELS / f"{request.param}.toml"))


@pytest.fixture(scope="module")
def ship():
    return dobc_sym.derive(dobc_sym.load_model(MODELS / "ship3.toml"))


# ------------------------------------------------------------------------------ the layout

def rebuild(tokens) -> sp.Expr:
    """The sum the tokens of a broken formula stand for: signs, factors, ( … )."""
    stack = [[sp.Integer(0), 1, None]]          # [sum so far, sign of the next term, factor]

    def flush(top):
        if top[2] is not None:
            top[0] += top[1] * top[2]
        top[1], top[2] = 1, None

    for kind, *value in tokens:
        top = stack[-1]
        if kind == "op":
            flush(top)
            top[1] = -1 if value[0] == "-" else 1
        elif kind in ("expr", "paren"):
            top[2] = value[0] if top[2] is None else top[2] * value[0]
        elif kind == "open":
            stack.append([sp.Integer(0), 1, None])
        elif kind == "close":
            flush(top)
            inner = stack.pop()[0]
            outer = stack[-1]
            outer[2] = inner if outer[2] is None else outer[2] * inner
    flush(stack[-1])
    return stack[0][0]


def test_a_long_sum_is_cut_between_its_terms_and_means_the_same():
    xs = sp.symbols("x1:31", real=True)
    k = sp.Symbol("kappa", real=True)
    e = sum((-1) ** i * (i + 1) * x * sp.sin(k) for i, x in enumerate(xs)) \
        + k * (xs[0] + xs[1]) ** 2
    rows = Layout(Printer(), TEX_LINE).rows(e)
    assert len(rows) > 2 and all(r.label is None for r in rows)
    assert all(r.tokens[0] == ("op", "+") or r.tokens[0] == ("op", "-") for r in rows[1:])
    assert sp.expand(rebuild([t for r in rows for t in r.tokens]) - e) == 0


def test_a_product_with_a_long_sum_is_cut_inside_the_parentheses():
    xs = sp.symbols("x1:25", real=True)
    m = sp.Symbol("m", positive=True)
    e = -(xs[0] + 2) * sum(x * sp.cos(x) for x in xs) / m
    rows = Layout(Printer(), TEX_LINE).rows(e)
    tokens = [t for r in rows for t in r.tokens]
    assert len(rows) > 1 and ("open",) in tokens and tokens[-1] == ("close",)
    assert sp.expand(rebuild(tokens) - e) == 0
    tex = tex_display(Printer(), e)
    # sympy writes −(x1 + 2) as (−x1 − 2): the rest 1/m·(−x1 − 2), then the sum cut
    assert tex.startswith("\\begin{align*}\n& \\frac{1}{m} \\left(- x_{1} - 2\\right) \\Bigl( ")
    assert tex.endswith("\\Bigr)\n\\end{align*}") and tex.count("\\\\\n&\\qquad {} + ") >= 1


def test_a_formula_that_fits_is_printed_as_before():
    x, y = sp.symbols("x y", real=True)
    e = sp.Matrix([x ** 2 - y, sp.sin(x) / y])
    printer = Printer()
    assert tex_display(printer, e) == f"\\[ {printer.latex(e)} \\]"
    assert mathml_display(printer, e) == printer.mathml(e, display=True)
    assert tex_display(printer, x - y, lhs=r"\sigma_{1}") == \
        "\\begin{align*}\n\\sigma_{1} &= x - y\n\\end{align*}"


def test_a_wide_matrix_is_shown_entry_by_entry(ship):
    printer = printer_for(ship)
    rows = Layout(printer, TEX_LINE).rows(sp.ImmutableMatrix(ship.l))     # 3×6, 58 em
    labels = [r.label for r in rows if r.label is not None]
    assert labels == [(j, k) for j in (1, 2, 3) for k in range(1, 7)]
    assert all(rows[i].tokens == (("expr", ship.l[j, k]),)
               for i, (j, k) in enumerate((j, k) for j in range(3) for k in range(6)))


# ------------------------------------------------------------------------------ MathML

def test_mathml_minus_and_products_of_words():
    lp, mp, om, th, uu, psi, x = sp.symbols("lp mp om th uu psi x", real=True)
    printer = Printer()
    spaced = '<mo lspace="0.1667em" rspace="0em">&#8290;</mo>'
    page = printer.mathml(lp * mp * om ** 2 * sp.sin(th))
    assert f"<mi>lp</mi>{spaced}<mi>mp</mi>{spaced}<msup><mi>om</mi>" in page
    assert f"</msup>{spaced}<mrow><mi>sin</mi>" in page
    page = printer.mathml(uu * sp.cos(psi) - x)
    assert f"<mi>uu</mi>{spaced}<mrow><mi>cos</mi>" in page and "<mo>&#8722;</mo><mi>x</mi>" in page
    # a product of one-letter factors stays tight, as 2x is written; a negative number keeps
    # its place as one argument of the power
    assert "<mn>2</mn><mo>&#8290;</mo><mi>&#968;</mi><mo>&#8290;</mo><mi>x</mi>" in \
        printer.mathml(2 * x * psi)
    assert printer.mathml(sp.Float(-1.5) ** x).count("<mo>&#8722;</mo><mn>1.5</mn>") == 1
    assert "<mo>-</mo>" not in printer.mathml(-x + sp.Interval(-1, 2).start)


def test_the_html_of_the_ship(ship):
    page = dobc_sym.report(ship, "html", simulation=False)
    assert "<mo>-</mo>" not in page and "<mn>-" not in page and "&#8722;" in page
    assert re.search(r'<mi>uu</mi><mo lspace="0.1667em" rspace="0em">&#8290;</mo>'
                     r"<mrow><mi>cos</mi>", page)
    assert page.count('<mtable class="lines"') >= 4           # the domain, l, ż, α, u


# ------------------------------------------------------------------------------ LaTeX

def pdf_images(pdf: bytes) -> list[tuple[float, float, float, float]]:
    """(left, bottom, width, height) in bp of each image pdfTeX placed in ``pdf``."""
    out = []
    for m in re.finditer(rb"stream\r?\n", pdf):
        try:
            data = zlib.decompress(pdf[m.end():pdf.find(b"endstream", m.end())])
        except zlib.error:
            continue
        for d in re.finditer(rb"1 0 0 1 ([-\d.]+) ([-\d.]+) cm\s*q\s*([\d.]+) 0 0 ([\d.]+) 0 0 cm"
                             rb"\s*q\s*([\d.]+) 0 0 ([\d.]+) 0 0 cm\s*/Im\d+ Do", data):
            x, y, sx, sy, w, h = map(float, d.groups())
            out.append((x, y, sx * w, sy * h))
    return out


@pytest.mark.skipif(PDFLATEX is None, reason="no pdflatex (make tools installs "
                    "texlive-latex-base where it can)")
def test_the_tex_fits_the_page(design, tmp_path):
    dobc_sym.report(design, tmp_path / "r.tex")
    run = subprocess.run([PDFLATEX, "-interaction=nonstopmode", "-halt-on-error",
                          "-no-shell-escape", "r.tex"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=180)
    assert run.returncode == 0, run.stdout[-3000:]
    log = (tmp_path / "r.log").read_text(errors="replace")
    overfull = [float(w) for w in re.findall(r"Overfull \\hbox \(([\d.]+)pt too wide\)", log)]
    assert max(overfull, default=0.0) <= 1.0, overfull
    assert "Float too large" not in log
    text = (tmp_path / "r.tex").read_text()
    assert text.count("\\begin{align*}") >= 3                 # ż, α and u at least
    if design.system.simulation is None:                      # the scalar cart-pole
        return
    # the figure, 2 × 3 panels of 8 × 2.6 in: drawn whole (its own aspect ratio) inside the
    # page's margins (letter, 612 × 792 bp, 2.2 cm = 62.4 bp)
    [(x, y, w, h)] = pdf_images((tmp_path / "r.pdf").read_bytes())
    assert h / w == pytest.approx(6 * 2.6 / 8, rel=0.01)
    assert x >= 62 and x + w <= 612 - 62 and y >= 62 and y + h <= 792 - 62


# ------------------------------------------------------------------------------ the browser

def test_the_ship_page_in_chromium(ship, tmp_path):
    from support.chromium import Browser, binary
    if binary() is None:
        pytest.skip("chromium is not installed (make tools installs it)")
    page = tmp_path / "ship.html"
    dobc_sym.report(ship, page, simulation=False)
    with Browser() as b:
        shown = b.open(page.as_uri(), 1200)
    assert shown["console"] == [] and shown["scrollWidth"] <= shown["clientWidth"]
    wide = [(key, w, box) for key, w, box in shown["formulas"] if w > box]
    assert wide == []
    # uu·cos ψ: a thin space (0.1667 em of the formulas' 17.6 px) between the two words
    gaps = [gap for before, after, gap in shown["products"]
            if before == "uu" and after.startswith("cos")]
    assert gaps and min(gaps) >= 2.0
