"""The design report and the notebook display of a vector model (#14): Markdown, LaTeX (compiled
with pdflatex where installed) and HTML (in headless Chromium as tests/test_report_html.py does),
hostile text escaped, and the numbers checked against the hand results of the two-link arm.

Hand results (tests/test_vector.py has their derivation): with P0 = 20 I and D = M(q2)⁻¹,
λ0 = 20/max λ_max(M) = 20/((3 + sqrt(74/9))/2) = 6.8172..., the fastest rate
ν = 20/min λ_min(M) = 20·λ_max(M(0))/det M(0) with det M(0) = 5/9 − 1/9 − 1/4 = 7/36, so
ν = 20·2.93374/(7/36) = 301.75..., the bound wd/λ0 = 2/λ0 and Euler's limit 2λ0/ν².
"""
import dataclasses
import io
import math
import re
from html.parser import HTMLParser

import pytest
import sympy as sp

import dobc_sym
from support.chromium import Browser, binary
from conftest import EXAMPLES
from dobc_sym.cli import main
from dobc_sym.reporting import document, report_files
from dobc_sym.reporting.escape import md, tex
from dobc_sym.reporting.math import one_line, printer_for
from test_report import HOSTILE, PDFLATEX, compile_tex

ARM = EXAMPLES / "arm2_torques.toml"
LAMBDA0 = 20 / ((3 + math.sqrt(74 / 9)) / 2)                     # 6.8172
NU = 20 * ((3 + math.sqrt(74 / 9)) / 2) / (7 / 36)                # 301.75


@pytest.fixture(autouse=True)
def fixed_date(monkeypatch):
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")


#: the arm with computed torque: poles -8, -8 for each joint (tests/test_vector.py checks α)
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


def formula_items(design):
    doc = document.build(design, version=dobc_sym.__version__)
    return doc, [i for s in doc.sections for i in s.items if i.expr is not None]


def number_after(text: str, words: str) -> float:
    """The number in '= 6.78348' following ``words`` (escaped Markdown: '\\= 6.78348')."""
    m = re.search(re.escape(words) + r".*?\\?= ([0-9.e+-]+)", text, flags=re.S)
    assert m, words
    return float(m.group(1))


# ------------------------------------------------------------------------------ Markdown

def test_markdown_shows_every_quantity_of_the_vector_design(arm, arm_md):
    text = arm_md
    doc, items = formula_items(arm)
    printer = printer_for(arm)
    blocks = re.findall(r"^\$\$(.*)\$\$$", text, flags=re.M)
    assert len(blocks) == len(items)
    for item, block in zip(items, blocks):
        assert block == one_line(printer.latex(item.expr)), item.key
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


# ------------------------------------------------------------------------------ hostile text

class _Tags(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    """A vector model (3 inputs, 2 disturbances, a constant D: no certification to wait for)
    under a path and a base name made of markup (the only free text a model file carries into
    a report: its names are identifiers, its comments are not read), an unused definition's
    warning, and a warning made of markup."""
    folder = tmp_path_factory.mktemp("h") / "\\input{" / "etc"
    folder.mkdir(parents=True)
    path = folder / "passwd} <script>alert(1)<!-- <math> $x$ **b** & #h.toml"
    path.write_text('name = "three"' + MISMATCHED.replace(
        "[dynamics]", '[definitions]\nk_9_ = "2*x1"\n[dynamics]'))
    design = dobc_sym.derive(dobc_sym.load_model(path))
    assert any("k_9_" in w for w in design.warnings)
    return dataclasses.replace(design, warnings=design.warnings + (HOSTILE,)), path


def test_no_text_from_the_model_file_can_inject_html(hostile):
    design, path = hostile
    page = dobc_sym.report(design, "html")
    parser = _Tags()
    parser.feed(page)
    assert "script" not in parser.tags and "<!--" not in page
    assert page.count("<math") == page.count("</math>") == parser.tags.count("math")
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "passwd} &lt;script&gt;alert(1)&lt;!-- &lt;math&gt;" in page
    assert str(path.parent) not in page and "/etc" not in page.replace("/etc/passwd}", "")


def test_no_text_from_the_model_file_can_inject_latex(hostile, tmp_path):
    design, _ = hostile
    dobc_sym.report(design, tmp_path / "r.tex", simulation=False)
    text = (tmp_path / "r.tex").read_text()
    assert "\\input" not in text and "<script" not in text and "$x$" not in text
    assert tex(HOSTILE) in text and "k\\_9\\_" in text
    if PDFLATEX:
        compile_tex(tmp_path)


def test_no_text_from_the_model_file_can_inject_markdown(hostile):
    design, _ = hostile
    text = report_files(design, "md", name="r.md")["r.md"].decode()
    for raw in ("<script", "</math>", "\\input{", "**b**", "$x$", "[l](u)", "<!--", "_i_"):
        assert not re.search(r"(?<!\\)" + re.escape(raw), text), raw
    assert md(HOSTILE) in text and "k\\_9\\_" in text
    assert "passwd\\} \\<script\\>alert(1)\\<\\!-- \\<math\\> \\$x\\$" in text


# ------------------------------------------------------------------------------ the command

def test_cli_writes_each_format(tmp_path, write_model, capsys):
    model = write_model(MISMATCHED, "three.toml")           # a constant D: quick to derive
    out = tmp_path / "out"
    out.mkdir()
    for name in ("r.md", "r.tex", "r.html"):
        assert main(["report", str(model), "-o", str(out / name)]) == 0
        assert capsys.readouterr().out == f"wrote {out / name}\n"
    assert sorted(p.name for p in out.iterdir()) == ["r.html", "r.md", "r.tex"]
    assert "decoupling matrix D(x), 2×2" in (out / "r.html").read_text()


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
