"""The texts of the generated files (issue #12 items 5 and 7).

* Every generated text states what beta is: its kind (``design.beta_kind``) and its source
  (``design.beta_reason``); a mismatched beta is not called -g0.
* What reaches a C comment or a Markdown code span cannot end it: C comments pass through
  :func:`dobc_sym.codegen.cprint.comment_text`, Markdown code spans through the README's
  escaping; formulas are printed by sympy from the whitelisted parse, whose names are
  identifiers, and the parser refuses any text that could print ``*/`` (``x1*/x2`` is no
  expression).  Checked on every example, a mismatched and a "none" beta, and formulas that
  divide products and multiply quotients.
"""
from __future__ import annotations

import re
import subprocess
import textwrap

import pytest

from conftest import EXAMPLES
from support.compilers import GCC, STRICT

import dobc_sym
from dobc_sym.backends import c as cgen
from dobc_sym.codegen.cprint import comment, comment_text
from dobc_sym.errors import ModelError


#: rho = 2 > r = 1 and not matched: beta = 0, kind "none"
LATE = """
    name = "late"
    states = ["x1", "x2"]
    input = "u"
    disturbance = "w"
    [parameters]
    a = 2.0
    [dynamics]
    f  = ["-a*x1 + x2", "-x2/(1 + x1*x1)"]
    g1 = ["1", "0"]
    g2 = ["0", "1"]
    h  = "x1"
    [observer]
    p0 = 3.0
    [controller]
    kind = "feedback_linearization"
    poles = [-2]
    references = ["yd"]
"""

#: formulas whose printing puts * and / next to each other as closely as sympy can
SLASHES = """
    name = "slashes"
    states = ["x1", "x2"]
    input = "u"
    disturbance = "w"
    [parameters]
    a = 2.0
    [dynamics]
    f  = ["x2", "-a*x1/x2*x1 - x2/(a*x1*x2)/(1 + x1**2)**-2"]
    g1 = ["0", "1/(a*x1)*x2"]
    g2 = ["0", "1"]
    h  = "x1"
    [domain]
    x1 = [1.0, 2.0]
    x2 = [1.0, 2.0]
    [observer]
    p0 = 3.0
"""


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """{model: C files} for maglev (mismatched), duffing (matched), LATE (none) and SLASHES."""
    paths = [EXAMPLES / "maglev.toml", EXAMPLES / "duffing.toml"]
    folder = tmp_path_factory.mktemp("models")
    for name, text in (("late", LATE), ("slashes", SLASHES)):
        paths.append(folder / f"{name}.toml")
        paths[-1].write_text(textwrap.dedent(text))
    return {p.stem: cgen.generate_files(dobc_sym.derive(dobc_sym.load_model(p))) for p in paths}


# ----------------------------------------------------------------------------- item 5: beta

def test_mismatched_beta_is_not_called_minus_g0(generated):
    files = generated["maglev"]
    reason = ("not matched: beta = -(sum_{i=rho..r} c_i L_g2 L_f^(i-1) h)/(L_g1 L_f^(r-1) h) "
              "removes the steady output offset of a constant disturbance (Yang, Chen & Li 2011)")
    for name, text in files.items():
        assert "-g0" not in text and "Theorem 3" not in text, name
    flat = {k: " ".join(re.sub(r"\n \*|\n   ", " ", v).split()) for k, v in files.items()}
    assert f"beta (mismatched): {reason}" in flat["maglev_dobc.h"]
    assert f"beta (mismatched): {reason}" in flat["maglev_dobc.c"]       # control's comment
    assert "| beta (mismatched) | `45*L*x1**2/(k*x3)` |" in files["README.md"]
    assert f"The disturbance gain: `beta (mismatched): {reason}`." in files["README.md"]


def test_matched_beta_names_its_kind_and_theorem_3(generated):
    files = generated["duffing"]
    text = "beta (matched): g1*g0 = g2 (eq. 11): beta = -g0 (Theorem 3)"
    assert f" *     {text}\n" in files["duffing_dobc.h"]
    assert "beta (matched): g1*g0 = g2 (eq. 11): beta = -g0" in files["duffing_dobc.c"]
    assert "| beta (matched) | `-1/kt` |" in files["README.md"]
    assert ("The disturbance gain: `beta (matched): g1·g0 = g2 (eq. 11): beta = -g0 "
            "(Theorem 3)`.") in files["README.md"]


def test_no_beta_says_none(generated):
    files = generated["late"]
    assert "| beta (none) | `0` |" in files["README.md"]
    assert " *     beta (none): not matched, and the disturbance reaches h later than the input" \
        in files["late_dobc.h"]
    assert "-g0" not in files["late_dobc.h"] + files["late_dobc.c"]


# ----------------------------------------------------------------------------- item 7: escaping

def test_comment_text_cannot_end_or_open_a_comment():
    assert comment_text("x1*/x2") == "x1* /x2"
    assert comment_text("a/*b*/c") == "a/ *b* /c"
    assert comment_text("*/*/") == "* / * /"
    assert comment_text("g1·g0\nint x;") == "g1*g0 int x;"
    assert comment_text("é") == "%C3%A9"
    lines = comment("    ", "end */ here " * 20, 40)
    body = "\n".join(lines)
    assert body.count("/*") == 1 and body.count("*/") == 1 and body.endswith("*/")


def well_formed_comments(text: str) -> None:
    """Every ``/*`` is closed by the next ``*/`` with no ``/*`` inside; no stray ``*/``."""
    pos = 0
    while True:
        start = text.find("/*", pos)
        stray = text.find("*/", pos)
        if start < 0:
            assert stray < 0, text[stray - 80:stray + 20]
            return
        assert stray < 0 or stray > start, text[stray - 80:stray + 20]
        end = text.find("*/", start + 2)
        assert end > 0, text[start:start + 80]
        assert "/*" not in text[start + 2:end], text[start:end + 2]
        pos = end + 2


def test_comments_and_code_spans_are_well_formed(generated):
    examples = {p.stem: cgen.generate_files(dobc_sym.derive(dobc_sym.load_model(p)))
                for p in sorted(EXAMPLES.glob("*.toml")) if p.stem not in generated}
    for model, files in {**generated, **examples}.items():
        for name, text in files.items():
            if name.endswith((".c", ".h")):
                well_formed_comments(text)
                assert text.isascii(), (model, name)
            else:    # a table row has its cells' bars and no others; code spans are closed
                for line in text.splitlines():
                    assert line.count("`") % 2 == 0, (model, line)
                    if line.startswith("| "):
                        cells = re.split(r"(?<!\\)\|", line)
                        assert len(cells) in (4, 5), (model, line)


def test_formulas_that_touch_star_and_slash_print_safely(generated):
    files = generated["slashes"]
    readme = files["README.md"]
    assert "*/" not in readme and "/*" not in readme
    assert "| L_f^(rho-1) h | `x2` |" in readme


@pytest.mark.parametrize("formula", ["x1*/x2", "x1/*x2*/", "x1 */ x2", "x1 # */"])
def test_the_parser_refuses_what_could_print_a_comment_terminator(write_model, formula):
    path = write_model(f"""
        name = "bad"
        states = ["x1", "x2"]
        input = "u"
        disturbance = "w"
        [dynamics]
        f  = ["x2", "{formula}"]
        g1 = ["0", "1"]
        g2 = ["0", "1"]
        h  = "x1"
    """)
    with pytest.raises(ModelError):
        dobc_sym.load_model(path)


@pytest.mark.parametrize("name", ["a*/b", "x\\n1", "x{{y}}", "_x", "x.y"])
def test_names_are_identifiers(write_model, name):
    path = write_model(f"""
        name = "bad"
        states = ["x1", "x2"]
        input = "u"
        disturbance = "w"
        [parameters]
        "{name}" = 1.0
        [dynamics]
        f  = ["x2", "-x1"]
        g1 = ["0", "1"]
        g2 = ["0", "1"]
        h  = "x1"
    """)
    with pytest.raises(ModelError):
        dobc_sym.load_model(path)


def test_hostile_formulas_compile(generated, tmp_path):
    if GCC is None:
        pytest.skip("gcc is not installed")
    for model in ("slashes", "late", "maglev"):
        for name, text in generated[model].items():
            (tmp_path / name).write_text(text)
        res = subprocess.run([GCC, *STRICT, "-c", str(tmp_path / f"{model}_dobc.c"), "-o",
                              str(tmp_path / f"{model}.o")], capture_output=True, text=True)
        assert res.returncode == 0 and not res.stderr, res.stderr
