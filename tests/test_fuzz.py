"""Fuzzing the untrusted inputs: random expression strings, random model shapes, random TOML text.

Every case must either succeed or raise ModelError / DerivationError — never another exception,
never a hang (each case is timed), never code execution (a canary file that a successful
injection would create must never appear).  `make test` runs a bounded number of examples;
DOBC_FUZZ_EXAMPLES=5000 runs longer.
"""
import math
import os
import time

import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dobc_sym
from dobc_sym.errors import DerivationError, ModelError
from dobc_sym.model import model_from_dict
from dobc_sym.model.parse import parse_expression

EXAMPLES = int(os.environ.get("DOBC_FUZZ_EXAMPLES", "120"))
CASE_SECONDS = 8.0
FUZZ = settings(max_examples=EXAMPLES, deadline=None,
                derandomize="DOBC_FUZZ_EXAMPLES" not in os.environ,  # make test: reproducible
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

x, y, a = sp.symbols("x y a", real=True)
NAMES = {"x": x, "y": y, "a": a}
CANARY = "CANARY_dobc"
PAYLOADS = [
    f"__import__('os').system('touch {CANARY}')",
    f"open('{CANARY}', 'w')",
    f"exec(\"open('{CANARY}','w')\")",
    f"eval(\"open('{CANARY}','w')\")",
    f"(lambda: open('{CANARY}', 'w'))()",
    f"[open('{CANARY}','w') for _ in 'a']",
    f"sin.__globals__['__builtins__']['open']('{CANARY}','w')",
    f"().__class__.__base__.__subclasses__()[0]('{CANARY}')",
    f"x.func('{CANARY}')", "x.__class__", "sympify('x')", "S('x')",
]
TOKENS = ["x", "y", "a", "q", "sin", "cos", "exp", "log", "sqrt", "atan2", "Abs", "sign", "pi",
          "E", "I", "oo", "+", "-", "*", "/", "**", "//", "%", "@", "(", ")", ",", ".", "[", "]",
          "0", "1", "2.5", "1e308", "1e999", "99999999", "0.0", "-", "lambda", ":", "if",
          "else", "'s'", "\"s\"", "=", "==", "<", "and", "not", "__import__", "x.real", "é",
          "\x00", "\n", " ", "j", "3j", "True", "None", "...", "{", "}", "#", ";", "\\"]


def expressions():
    leaves = st.sampled_from(["x", "y", "a", "2", "0.5", "pi", "1e300", "0", "-1"])

    def extend(inner):
        unary = st.sampled_from(["sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "asin",
                                 "acos", "atan", "Abs", "sign", "cosh", "sinh", "-", "+"])
        binary = st.sampled_from(["+", "-", "*", "/", "**"])
        return st.one_of(
            st.builds(lambda f, e: f"{f}({e})" if f not in "+-" else f"{f}({e})", unary, inner),
            st.builds(lambda l, o, r: f"({l}){o}({r})", inner, binary, inner),
            st.builds(lambda l, r: f"atan2({l}, {r})", inner, inner),
            st.builds(lambda e, k: f"({e})**{k}", inner,
                      st.sampled_from(["2", "3", "-1", "0.5", "99999999", "1001", "x"])))
    return st.recursive(leaves, extend, max_leaves=40)


def noise():
    return st.lists(st.sampled_from(TOKENS), max_size=25).map("".join)


ANY_TEXT = st.one_of(expressions(), noise(), st.sampled_from(PAYLOADS), st.text(max_size=40),
                     st.builds(lambda n: "(" * n + "x" + ")" * n, st.integers(0, 400)),
                     st.builds(lambda n: "+".join(["x"] * n), st.integers(1, 3000)))


def timed(fn, *args, **kw):
    t = time.monotonic()
    try:
        return fn(*args, **kw)
    finally:
        assert time.monotonic() - t < CASE_SECONDS, "a case took too long"


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    yield tmp_path
    assert not (tmp_path / CANARY).exists(), "an injected string ran"


@FUZZ
@given(text=ANY_TEXT)
def test_expression_strings(text, in_tmp):
    try:
        expr = timed(parse_expression, text, NAMES)
    except ModelError:
        return
    assert isinstance(expr, sp.Expr)
    assert expr.free_symbols <= {x, y, a}
    assert not expr.has(sp.zoo, sp.nan, sp.oo)


def scalars():
    return st.one_of(ANY_TEXT, st.integers(-10**30, 10**30), st.floats(allow_nan=True),
                     st.booleans(), st.none(), st.just([]), st.just({}))


def vectors(n):
    return st.one_of(st.lists(scalars(), min_size=0, max_size=4),
                     st.lists(st.one_of(expressions(), st.sampled_from(["0", "1", "x1", "x2"])),
                              min_size=n, max_size=n),
                     scalars())


@st.composite
def model_docs(draw):
    states = draw(st.one_of(st.just(["x1", "x2"]), st.lists(st.sampled_from(
        ["x1", "x2", "x", "sin", "p0", "é", "", "1x", "a"]), max_size=3), scalars()))
    n = len(states) if isinstance(states, list) else 2
    good = lambda: st.lists(st.sampled_from(["0", "1", "x1", "x2", "a*x1", "-x2", "sin(x1)"]),  # noqa: E731
                            min_size=n, max_size=n)
    dyn = {"f": draw(st.one_of(good(), vectors(n))), "g1": draw(st.one_of(good(), vectors(n))),
           "g2": draw(st.one_of(good(), vectors(n))),
           "h": draw(st.one_of(st.sampled_from(["x1", "x2", "x1 + x2"]), scalars()))}
    doc = {"states": states, "dynamics": draw(st.one_of(st.just(dyn), scalars())),
           "parameters": draw(st.one_of(st.just({"a": 2.0}), st.dictionaries(
               st.sampled_from(["a", "b", "x1", "pi", "lambda", "m"]),
               st.one_of(st.floats(allow_nan=True), st.integers(), st.text(max_size=3),
                         st.booleans()), max_size=3))),
           "observer": draw(st.one_of(st.just({"p0": 3.0}), st.dictionaries(
               st.sampled_from(["p0", "disturbance_rate", "error_bound", "gain"]),
               st.one_of(st.floats(allow_nan=True), st.integers(-5, 5), st.text(max_size=2)),
               max_size=3), scalars()))}
    if draw(st.booleans()):
        doc["domain"] = draw(st.dictionaries(st.sampled_from(["x1", "x2", "x3"]), st.one_of(
            st.lists(st.floats(-3, 3), min_size=2, max_size=2), scalars()), max_size=2))
    if draw(st.booleans()):
        doc["controller"] = draw(st.one_of(st.fixed_dictionaries({
            "references": st.one_of(st.just(["r"]), st.lists(st.text(max_size=3), max_size=2)),
            "alpha": st.one_of(st.just("r - x1 - x2"), ANY_TEXT)}), st.fixed_dictionaries({
                "kind": st.sampled_from(["feedback_linearization", "expression", "magic"]),
                "poles": st.lists(st.one_of(st.integers(-9, 3), st.sampled_from(
                    ["-1+2j", "-1-2j", "x", "1e999j"])), max_size=3)}), scalars()))
    if draw(st.booleans()):
        doc[draw(st.sampled_from(["name", "input", "disturbance", "extra"]))] = draw(scalars())
    return doc


@FUZZ
@given(doc=model_docs())
def test_model_shapes(doc, in_tmp):
    try:
        system = timed(model_from_dict, doc, source="fuzz.toml", default_name="fuzz")
    except ModelError as exc:
        assert str(exc).startswith("fuzz.toml: ")
        return
    try:
        design = timed(lambda s: dobc_sym.derive(s, time_budget=3.0), system)
    except (ModelError, DerivationError):
        return
    assert isinstance(design.relative_degree, int)
    design.to_json()


@FUZZ
@given(text=st.one_of(st.text(max_size=300), st.binary(max_size=200).map(
    lambda b: b.decode("latin-1")), st.builds(lambda s: f'states = ["x"]\n{s}', st.text(max_size=80))))
def test_toml_text(text, in_tmp):
    path = in_tmp / "m.toml"
    path.write_bytes(text.encode("utf-8", errors="replace"))
    try:
        timed(dobc_sym.load_model, path)
    except ModelError as exc:
        assert str(exc).startswith(str(path))


def test_huge_and_deep_models_are_bounded(in_tmp):
    base = {"states": ["x1", "x2"], "parameters": {"a": 2.0}, "observer": {"p0": 1.0},
            "dynamics": {"f": ["x2", "-x1"], "g1": ["0", "1"], "g2": ["0", "1"], "h": "x1"}}
    for h in ["x1**99999999", "exp(" * 99 + "x1" + ")" * 99, "(x1 + x2)**1000",
              "x1**(x2**(x1**(x2**x1)))", "+".join(f"x1**{k}" for k in range(300))]:
        doc = {**base, "dynamics": {**base["dynamics"], "h": h}}
        try:
            s = timed(model_from_dict, doc, source="m", default_name="m")
            timed(lambda s: dobc_sym.derive(s, time_budget=3.0), s)
        except (ModelError, DerivationError):
            pass
    names = {**base, "states": ["x" * 65, "x2"]}
    with pytest.raises(ModelError, match="not a valid name"):
        model_from_dict(names, source="m", default_name="m")
    assert math.isfinite(1.0)


def test_time_limit_interrupts_and_cleans_up():
    import signal

    from dobc_sym.budget import BudgetExceeded, time_limit

    t = time.monotonic()
    with pytest.raises(BudgetExceeded, match="spinning took longer than the time budget"):
        with time_limit(0.2, "spinning"):
            while True:
                sum(range(1000))
    assert time.monotonic() - t < 2.0
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    with time_limit(5.0, "quick"):
        pass
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


# Issue #12 item 9: one budget bounds every symbolic stage of a command, and memory is bounded
def _big_model(n: int) -> str:
    f = [f"x{i + 1} + sin(x{i})*x{min(i + 2, n)}" for i in range(1, n)] + ["-x1 - x2*cos(x3)"]
    unit = ["0"] * (n - 1) + ["1"]
    q = lambda items: "[" + ", ".join(f'"{s}"' for s in items) + "]"  # noqa: E731
    return (f"states = {q(f'x{i}' for i in range(1, n + 1))}\n[dynamics]\nf = {q(f)}\n"
            f"g1 = {q(unit)}\ng2 = {q(unit)}\nh = \"x1\"\n[observer]\np0 = 1.0\n")


def test_the_budget_bounds_the_whole_command(in_tmp):
    import subprocess
    import sys

    from conftest import ROOT
    path = in_tmp / "big50.toml"
    path.write_text(_big_model(50))       # L_f^49 h of 50 coupled states: minutes of work
    start = time.monotonic()
    run = subprocess.run([sys.executable, "-m", "dobc_sym", "derive", str(path),
                          "--time-budget", "2"], capture_output=True, text=True, cwd=ROOT)
    wall = time.monotonic() - start
    assert run.returncode == 2 and wall < 2 + 5, (wall, run.stderr)
    # the stage that was running is named: the Lie derivatives' own limit, or the stage of the
    # disturbance's relative degree that computes them (the chain is computed inside it)
    assert ("computing L_f^" in run.stderr or "the relative degree from the disturbance "
            "(L_g2 L_f^k h) took longer" in run.stderr), run.stderr
    assert "took longer than the time budget of 2 s" in run.stderr


def test_printing_is_inside_the_budget():
    from support.chain import chain_system

    from dobc_sym.budget import BudgetExceeded, scope
    design = dobc_sym.derive(chain_system(10))   # printed over common subexpressions
    with pytest.raises(BudgetExceeded, match="printing the derivation took longer"):
        with scope(0.01):
            design.to_json()


def test_the_graph_has_a_size_limit(monkeypatch):
    from support.chain import chain_system

    from dobc_sym.symbolic import graph
    monkeypatch.setattr(graph, "MAX_NODES", 500)
    with pytest.raises(DerivationError, match=r"computing L_f\^\d+ h: the expressions grew past "
                                              r"500 distinct operations"):
        dobc_sym.derive(chain_system(12))


def test_nested_time_limits_end_only_their_own_work():
    from dobc_sym.budget import BudgetExceeded, time_limit
    with time_limit(30.0, "outermost"):
        with pytest.raises(BudgetExceeded, match="inner took longer"):
            with time_limit(0.1, "inner"):
                while True:
                    sum(range(1000))
        t = time.monotonic()
        with pytest.raises(BudgetExceeded, match="middle took longer"):
            with time_limit(0.3, "middle"):
                with time_limit(60.0, "long inner"):
                    while time.monotonic() - t < 20:
                        sum(range(1000))
        assert time.monotonic() - t < 2
