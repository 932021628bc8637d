"""Python's keywords are names a model may declare (#20: the audit's state ``lambda``).

λ is a wheel's slip ratio or a Lagrange multiplier; ``in``, ``if``, ``class``, ``None`` are
as much a model's own spellings as ``x1``.  The expression language gives no keyword a meaning
(and, or, not, if-else, in, is, lambda are refused), so a declared keyword is read as the
model's name wherever it stands (dobc_sym/model/parse.py), and an undeclared one is refused
as before.  Every output of such a model is checked here: the derivation against a hand
derivation, the C compiled with strict flags and run, the TOML writer, the cache,
python-control, and the bytes of every target under two hash seeds.

The model (KEYWORDS): states (lambda, in), input if, disturbance None, parameters class = 2,
True = 3, int = 1/2, reference for, definition def = class*lambda + True*in;
lambda' = in, in' = -def + if + (1 + int*lambda**2) None, h = lambda, p0 = 4 given.
By hand: rho = 2, L_f h = in, n = L_g2 L_f h = 1 + int*lambda**2, over lambda in [-1, 1]
n0 = 1 (at 0) and n_max = 3/2 (at ±1), the Euler limit 2/(p0 n_max) = 1/3; p = p0*in,
l = (0, p0), z' = -p0 n (z + p0 in) - p0 (-def + if), w_hat = z + p0 in; g1 = (0, 1) so
g0 = n, beta = -n; alpha = def - 4 (lambda - for) - 4 in, u = alpha + beta w_hat.
"""
from __future__ import annotations

import hashlib
import json
import keyword
import os
import subprocess
import sys

import numpy as np
import pytest
import sympy as sp

from support.compilers import GCC, STRICT_PROTOTYPES, needs_gcc

import dobc_sym
from dobc_sym.errors import ModelError
from dobc_sym.model.parse import check_name, parse_expression

KEYWORDS = """
    name = "kw"
    states = ["lambda", "in"]
    input = "if"
    disturbance = "None"

    [parameters]
    class = 2.0
    True = 3.0
    int = 0.5

    [definitions]
    def = "class*lambda + True*in"

    [dynamics]
    f = ["in", "-def"]
    g1 = ["0", "1"]
    g2 = ["0", "1 + int*lambda**2"]
    h = "lambda"

    [observer]
    p0 = 4.0

    [domain]
    lambda = [-1.0, 1.0]
    in = [-2.0, 2.0]

    [controller]
    references = ["for"]
    alpha = "def - 4*(lambda - for) - 4*in"

    [simulation]
    t_final = 1.0
    dt = 0.01
    x0 = [0.1, 0.0]
    references = { for = "0.5" }

    [simulation.disturbance]
    t = [0.0, 0.5, 1.0]
    None = [0.0, 1.0, 1.0]
"""

#: two inputs and two disturbances named by keywords, g1 = g2 = I, P0 = diag(3, 5) given:
#: phi = x, D = I, z' = -P0 (z + P0 x) - P0 (f + u) with f = (-class*lambda, -in)
VECTOR = """
    name = "kwv"
    states = ["lambda", "in"]
    inputs = ["if", "else"]
    disturbances = ["None", "pass"]
    [parameters]
    class = 2.0
    [dynamics]
    f = ["-class*lambda", "-in"]
    g1 = [["1", "0"], ["0", "1"]]
    g2 = [["1", "0"], ["0", "1"]]
    h = ["lambda", "in"]
    [observer]
    P0 = [[3.0, 0.0], [0.0, 5.0]]
"""

#: every keyword a model may spell (``_`` is no model name: names start with a letter)
ALL = sorted({*keyword.kwlist, *keyword.softkwlist} - {"_"})

P0 = 4.0
#: the model's parameter values, and the values the C driver sets its fields to
VALUES = {"class": 2.0, "True": 3.0, "int": 0.5}
SET = {"class": 2.5, "True": 1.5, "int": 2.0}


def _hand(lam, inn, z, u_in, w_hat, ref, params=VALUES):
    """The hand derivation of the module docstring at one point: (z', w_hat, u)."""
    n = 1 + params["int"] * lam ** 2
    define = params["class"] * lam + params["True"] * inn
    z_dot = -P0 * n * (z + P0 * inn) - P0 * (-define + u_in)
    alpha = define - 4 * (lam - ref) - 4 * inn
    return z_dot, z + P0 * inn, alpha - n * w_hat


# ------------------------------------------------------------------ the parser

@pytest.mark.parametrize("word", ALL)
def test_every_keyword_is_a_name(word):
    s = sp.Symbol(word, real=True)
    assert check_name(word, what="state") == word
    got = parse_expression(f"2*{word} + sin({word})**2 - {word}/(1 + {word}**2)", {word: s})
    assert sp.simplify(got - (2 * s + sp.sin(s) ** 2 - s / (1 + s ** 2))) == 0


@pytest.mark.parametrize("text", ["in\r+ lambda", "in +\r\nlambda", "(in\n# lambda\n)+lambda",
                                  "in\t+\tlambda"])
def test_keywords_across_lines_and_comments(text):
    # a lone carriage return ends no line for Python's tokenizer, nor for the placeholders
    lam, inn = sp.Symbol("lambda"), sp.Symbol("in")
    assert parse_expression(text, {"lambda": lam, "in": inn}) == lam + inn


def test_all_keywords_in_one_expression():
    # more distinct keywords than any other test: each has a placeholder of its own
    names = {w: sp.Symbol(w) for w in ALL}
    got = parse_expression(" + ".join(f"{k + 1}*{w}" for k, w in enumerate(ALL)), names)
    assert got == sum((k + 1) * names[w] for k, w in enumerate(ALL))


@pytest.mark.parametrize("text, words", [
    ("x if y else x", r"IfExp is not allowed .*step\(x\)"),
    ("x and y", "BoolOp is not allowed"),
    ("not x", "operator not allowed in 'not x'"),
    ("x in y", "Compare is not allowed"),
    ("True", "only real numbers"),
    ("None", "only real numbers"),
    ("lambda x: x", "Lambda is not allowed"),
])
def test_an_undeclared_keyword_is_still_refused(text, words):
    with pytest.raises(ModelError, match=words):
        parse_expression(text, {"x": sp.Symbol("x"), "y": sp.Symbol("y")})


@pytest.mark.parametrize("text, words", [
    ("lambda(in)", r"call of a function that is not allowed .* in 'lambda\(in\)'"),
    ("lambda + foo", "unknown name 'foo': 'foo'"),
    ("sin(lambda=1)", r"keyword arguments are not allowed in 'sin\(lambda=1\)'"),
    ("lambda if in else lambda", "IfExp is not allowed .* in 'lambda if in else lambda'"),
    ("2lambda", "'2lambda' is not a valid expression"),
    ("0x1in", "'0x1in' is not a valid expression"),     # never a hex literal
    ("in + (lambda", r"'in \+ \(lambda' is not a valid expression"),
    ("lambda**in**1e400", "'1e400': the number is not finite"),
])
def test_messages_quote_the_text_as_written(text, words):
    with pytest.raises(ModelError, match=words):
        parse_expression(text, {"lambda": sp.Symbol("lambda"), "in": sp.Symbol("in")})


@pytest.mark.parametrize("text", ["-x1 - if*x2 + _g", "_g", "if + _g*_h"])
def test_a_name_spelled_like_a_placeholder_is_unknown(text):
    """The review's find: with a parameter ``if``, an undeclared ``_g`` (the placeholder ``if``
    was read through) was taken for ``if``.  A placeholder is never a word of the text."""
    names = {"if": sp.Symbol("if"), "x1": sp.Symbol("x1"), "x2": sp.Symbol("x2")}
    with pytest.raises(ModelError, match="unknown name '_[gh]'"):
        parse_expression(text, names)
    assert parse_expression("-x1 - if*x2", names) == -names["x1"] - names["if"] * names["x2"]


def test_a_keyword_the_field_may_not_use_is_named(write_model):
    text = KEYWORDS.replace('f = ["in", "-def"]', 'f = ["in", "-def + for"]')
    with pytest.raises(ModelError, match="dynamics.f.*'for' is the model's reference"):
        dobc_sym.load_model(write_model(text))


def test_a_keyword_definition_used_before_it_is_defined(write_model):
    text = KEYWORDS.replace('def = "class*lambda + True*in"',
                            'pass = "def + 1"\n    def = "class*lambda + True*in"')
    with pytest.raises(ModelError, match="definitions.pass.*uses the definition 'def' before"):
        dobc_sym.load_model(write_model(text))


# ------------------------------------------------------------------ the design

def _symbols(d) -> dict:
    s = d.system
    return {x.name: x for x in (*s.states, *s.parameters, *s.references, s.input,
                                s.disturbance)}


def test_the_keyword_model_derives_as_by_hand(write_model):
    d = dobc_sym.derive(dobc_sym.load_model(write_model(KEYWORDS)))
    data = json.loads(d.to_json())
    assert data["states"] == ["lambda", "in"] and data["input"] == "if"
    assert data["disturbance"] == "None" and data["references"] == ["for"]
    assert data["parameters"] == {"class": 2, "True": 3, "int": 0.5}
    assert data["relative_degree"] == 2 and data["p0"] == 4
    assert data["n0"] == 1.0 and data["n_max"] == 1.5
    assert data["max_euler_step"] == pytest.approx(1 / 3, rel=1e-15)
    names = _symbols(d)
    back = {**names, "p0": d.p0_symbol, "z": d.z_symbol, "w_hat": d.w_hat_symbol}
    lam, inn, cls, tru, it = (names[k] for k in ("lambda", "in", "class", "True", "int"))
    P, Z, W = d.p0_symbol, d.z_symbol, d.w_hat_symbol
    n = 1 + it * lam ** 2
    define = cls * lam + tru * inn
    want = {"n": n, "p": P * inn, "g0": n, "beta": -n,
            "alpha": define - 4 * (lam - names["for"]) - 4 * inn}
    want["control"] = want["alpha"] - n * W
    for key, value in want.items():
        assert sp.expand(parse_expression(data[key], back) - value) == 0, key
    z_dot = -P * n * (Z + P * inn) - P * (-define + names["if"])
    assert sp.expand(parse_expression(data["observer"]["z_dot"], back) - z_dot) == 0
    assert sp.expand(parse_expression(data["observer"]["w_hat"], back) - (Z + P * inn)) == 0


def test_the_python_api_takes_keyword_symbols(write_model):
    lam, inn, u, w, cls = (sp.Symbol(k, real=True) for k in ("lambda", "in", "if", "None",
                                                             "class"))
    system = dobc_sym.ControlAffineSystem(
        states=[lam, inn], f=[inn, -cls * lam], g1=[0, 1], g2=[0, 1 + lam ** 2], h=lam,
        input=u, disturbance=w, parameters={cls: 2.0}, p0=4.0,
        domain={lam: (-1.0, 1.0)}, name="api")
    data = json.loads(dobc_sym.derive(system).to_json())
    # n = L_g2 L_f h = 1 + lambda**2, 1 at its least over [-1, 1], 2 at its most
    assert sp.expand(parse_expression(data["n"], {"lambda": lam}) - (1 + lam ** 2)) == 0
    assert data["n0"] == 1.0 and data["n_max"] == 2.0
    back = dobc_sym.load_model(write_model(system.to_toml()))
    assert back.states == (lam, inn) and back.input == u and back.disturbance == w
    assert back.f == system.f and back.g2 == system.g2


def test_the_toml_writer_round_trips(write_model, tmp_path):
    system = dobc_sym.load_model(write_model(KEYWORDS))
    text = system.to_toml()
    for line in ('states = ["lambda", "in"]', 'input = "if"', 'disturbance = "None"',
                 "class = 2", "True = 3", 'references = ["for"]', "for = \"0.5\"",
                 "None = [0.0, 1.0, 1.0]"):
        assert line in text.splitlines(), line
    again = dobc_sym.load_model(write_model(text, "again.toml"))
    assert again.to_toml() == text
    assert again.states == system.states and again.f == system.f and again.g2 == system.g2
    assert dobc_sym.derive(again).to_json() == dobc_sym.derive(system).to_json()


def test_the_design_cache_reads_back(write_model, tmp_path):
    system = dobc_sym.load_model(write_model(KEYWORDS))
    d = dobc_sym.derive(system)
    d.save(tmp_path / "kw.cache")
    assert dobc_sym.load_design(system, tmp_path / "kw.cache").to_json() == d.to_json()


def test_python_control_names_the_signals_after_the_model(write_model):
    d = dobc_sym.derive(dobc_sym.load_model(write_model(KEYWORDS)))
    blocks = dobc_sym.to_control(d)
    assert blocks.plant.input_labels == ["if", "None"]
    assert blocks.plant.output_labels == ["y", "lambda", "in"]
    assert blocks.closed_loop.input_labels == ["None", "for"]
    assert blocks.plant.params == {"class": 2.0, "True": 3.0, "int": 0.5, "p0": 4.0}
    # f + g1 u + g2 w at lambda = 0.1, in = 0.2, if = 0.25, None = 0.5, by hand:
    # (0.2, -(2*0.1 + 3*0.2) + 0.25 + (1 + 0.5*0.01)*0.5)
    rate = blocks.plant.dynamics(0.0, np.array([0.1, 0.2]), np.array([0.25, 0.5]))
    assert rate == pytest.approx([0.2, -0.8 + 0.25 + 1.005 * 0.5], rel=1e-13)


def test_simulate_names_the_columns_after_the_model(write_model):
    result = dobc_sym.simulate(dobc_sym.derive(dobc_sym.load_model(write_model(KEYWORDS))))
    cols = result.columns()
    assert {"lambda_dobc", "in_dobc", "if_dobc", "None", "None_hat_dobc"} <= set(cols)
    # at t = 0: x = (0.1, 0), w_hat = 0, for = 0.5: u = alpha = 2*0.1 + 4*(0.5 - 0.1) = 1.8
    assert cols["u_dobc"][0] == pytest.approx(1.8, rel=1e-14)
    assert cols["lambda_dobc"][0] == 0.1
    assert cols["None"][50] == pytest.approx(1.0, rel=1e-14)       # the load at t = 0.5


# ------------------------------------------------------------------ the C

SCALAR_DRIVER = r"""
#include <stdio.h>
#include "kw_dobc.h"
int main(void) {
    kw_params p; kw_params_default(&p);
    double x[kw_NX] = {0.1, 0.2}, r[kw_NR] = {0.5}, z = 0.125, zd = 0.0;
    kw_observer_rhs(x, &z, 0.25, &p, &zd);
    printf("%.17g %.17g %.17g\n", zd, kw_disturbance_estimate(x, &z, &p),
           kw_control(x, 0.5, r, &p));
    p.class_ = 2.5; p.True = 1.5; p.int_ = 2.0;
    kw_observer_rhs(x, &z, 0.25, &p, &zd);
    printf("%.17g %.17g %.17g\n", zd, kw_disturbance_estimate(x, &z, &p),
           kw_control(x, 0.5, r, &p));
    return 0;
}
"""

VECTOR_DRIVER = r"""
#include <stdio.h>
#include "kwv_dobc.h"
int main(void) {
    kwv_params p; kwv_params_default(&p);
    double x[kwv_NX] = {0.1, 0.2}, z[kwv_NW] = {0.0, 0.0}, u[kwv_NU] = {0.5, 0.25}, zd[kwv_NW];
    kwv_observer_rhs(x, z, u, &p, zd);
    printf("%.17g %.17g\n", zd[0], zd[1]);
    return 0;
}
"""


def _run_c(files: dict, folder, name: str, driver: str) -> list:
    folder.mkdir(parents=True)
    for fname, data in files.items():
        (folder / fname).write_bytes(data)
    (folder / "driver.c").write_text(driver)
    res = subprocess.run([GCC, *STRICT_PROTOTYPES, "-I", str(folder),
                          str(folder / f"{name}_dobc.c"), str(folder / "driver.c"),
                          "-o", str(folder / "driver"), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    out = subprocess.run([str(folder / "driver")], capture_output=True, text=True, check=True)
    return [[float(v) for v in line.split()] for line in out.stdout.splitlines()]


@needs_gcc
@pytest.mark.parametrize("discretization", ["lowpass", "euler", "rk4"])
def test_the_c_compiles_and_computes_the_hand_values(discretization, write_model, tmp_path):
    d = dobc_sym.derive(dobc_sym.load_model(write_model(KEYWORDS)))
    files = dobc_sym.generate(d, "c", discretization=discretization)
    rows = _run_c(files, tmp_path / "c", "kw", SCALAR_DRIVER)
    assert rows[0] == pytest.approx(_hand(0.1, 0.2, 0.125, 0.25, 0.5, 0.5), rel=1e-14)
    # the fields p.class_, p.True and p.int_ are the model's class, True and int
    assert rows[1] == pytest.approx(_hand(0.1, 0.2, 0.125, 0.25, 0.5, 0.5, SET), rel=1e-14)


@needs_gcc
def test_the_vector_c_compiles_and_computes_the_hand_values(write_model, tmp_path):
    d = dobc_sym.derive(dobc_sym.load_model(write_model(VECTOR)))
    rows = _run_c(dobc_sym.generate(d, "c"), tmp_path / "c", "kwv", VECTOR_DRIVER)
    # z = 0, x = (0.1, 0.2), u = (0.5, 0.25): -3 (-2*0.1 + 0.5) - 3 (3*0.1) = -1.8 and
    # -5 (-0.2 + 0.25) - 5 (5*0.2) = -5.25
    assert rows == [pytest.approx([-1.8, -5.25], rel=1e-14)]


# ------------------------------------------------------------------ every output's bytes

#: run in a fresh process per hash seed: every output of the two models, as SHA-256s
_EVERY_OUTPUT = r"""
import hashlib, json, sys, tempfile, pathlib
import dobc_sym
from dobc_sym.reporting import report_files
out = {}
for path in sys.argv[1:]:
    system = dobc_sym.load_model(path)
    d = dobc_sym.derive(system)
    files = {"derive.txt": d.to_text().encode(), "derive.json": d.to_json().encode(),
             "model.toml": system.to_toml().encode()}
    for target, options in (("c", {"discretization": "lowpass"}), ("c", {"discretization": "rk4"}),
                            ("casadi", {}), ("casadi-c", {}), ("fmu", {"source_only": True})):
        for name, data in dobc_sym.generate(d, target, **options).items():
            files[f"{target}-{options.get('discretization', '')}/{name}"] = data
    for fmt in ("md", "html", "tex"):
        for name, data in report_files(d, fmt, simulation=not d.system.is_vector).items():
            files[f"report/{name}"] = data
    if not d.system.is_vector:
        files["simulate.csv"] = dobc_sym.simulate(d).to_csv()
    with tempfile.TemporaryDirectory() as tmp:
        d.save(pathlib.Path(tmp) / "c.json")
        files["cache"] = (pathlib.Path(tmp) / "c.json").read_bytes()
    for name, data in files.items():
        out[f"{path}:{name}"] = hashlib.sha256(data).hexdigest()
print(json.dumps(out, sort_keys=True))
"""


def test_every_output_is_the_same_under_two_hash_seeds(write_model, tmp_path):
    models = [str(write_model(KEYWORDS, "kw.toml")), str(write_model(VECTOR, "kwv.toml"))]
    runs = []
    for seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": seed, "SOURCE_DATE_EPOCH": "1700000000"}
        res = subprocess.run([sys.executable, "-c", _EVERY_OUTPUT, *models], env=env,
                             capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, res.stderr
        runs.append(json.loads(res.stdout))
    assert runs[0] == runs[1]
    assert any(k.endswith("kw.toml:fmu-/kw.fmu") for k in runs[0])
    assert any("report/kw-report.tex" in k for k in runs[0])


# ------------------------------------------------------------------ the model's own name

@needs_gcc
@pytest.mark.parametrize("name", ["int", "while", "double"])
def test_a_model_named_after_a_c_keyword(name, write_model, tmp_path):
    """The model's name only ever begins longer C identifiers (int_dobc_step, int_params,
    int_NX, int_dobc.h), so a C keyword is a name like any other: the C computes the hand
    values of the kw model, and its FMU builds and validates."""
    text = KEYWORDS.replace('name = "kw"', f'name = "{name}"')
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    assert d.system.name == name
    driver = SCALAR_DRIVER.replace("kw_", f"{name}_")
    rows = _run_c(dobc_sym.generate(d, "c"), tmp_path / "c", name, driver)
    assert rows[0] == pytest.approx(_hand(0.1, 0.2, 0.125, 0.25, 0.5, 0.5), rel=1e-14)
    validation = pytest.importorskip("fmpy.validation")
    from dobc_sym.backends import fmu as fmu_target
    if fmu_target.build.missing() is not None:
        pytest.skip(f"no FMU binary can be built here: {fmu_target.build.missing()}")
    fmu = tmp_path / f"{name}.fmu"
    fmu.write_bytes(dobc_sym.generate(d, "fmu")[f"{name}.fmu"])
    assert validation.validate_fmu(str(fmu)) == []
