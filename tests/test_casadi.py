"""The CasADi backend (dobc_sym/backends/casadi.py): Functions, saved files, CasADi-generated C.

Every Function is compared with a direct sympy evaluation of the paper's formulas (computed here
from f, g1, g2, h with sympy's own diff, not read from the Derivation) at 1000 random points, on
Duffing (examples/duffing.toml), a rho = 1 pendulum-like system and a rho = 3 chain, both full of
the parser's functions.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import dobc_sym
from dobc_sym import CodegenError, ControlAffineSystem, DerivationError, ModelError
from dobc_sym.backends.casadi import generate_files
from dobc_sym.casadi_design import SIGNATURES, function, to_casadi
from dobc_sym.codegen.casadi import Translator
from dobc_sym.model.parse import CONSTANTS, FUNCTIONS, parse_expression
from conftest import EXAMPLES
from test_derivation import THREE_INPUTS
from dobc_sym.cli import main

ROOT = Path(__file__).resolve().parent.parent
N_POINTS = 1000
RTOL = 1e-12
R = {"real": True}


# --------------------------------------------------------------------------- systems

def pendulum() -> ControlAffineSystem:
    """rho = 1 (h contains the velocity), no references, every function of the parser."""
    th, om = sp.symbols("th om", **R)
    a, b, J, kb, k, k1, k2 = sp.symbols("a b J kb k k1 k2", **R)
    f = [om,
         -a * sp.sin(th) - b * om * sp.Abs(om) + sp.tanh(th) * sp.exp(-th**2)
         + sp.cosh(om / 4) / (2 + sp.sinh(th)**2) + sp.pi / 10]
    g1 = [0, kb * (2 + sp.cos(th))]
    g2 = [0, 1 / J]
    h = om + k * sp.atan(th) + sp.sqrt(1 + th**2) - sp.log(2 + th**2)
    alpha = (-(k1 * th + k2 * om) / (kb * (2 + sp.cos(th)))
             + sp.sign(th) * sp.asin(sp.tanh(th)) / 3
             + sp.acos(om / sp.sqrt(1 + om**2)) / 5 + sp.atan2(om, 1 + th**2) / 7
             + (1 + th**2)**sp.Rational(3, 2) / 10 + (2 + sp.sin(th))**sp.Rational(1, 3)
             + (2 + sp.cos(om))**th / 11 + sp.E * sp.tan(th / 3) + om**sp.Float(2.0) / 13)
    params = {a: 9.81, b: 0.5, J: 0.25, kb: 1.5, k: 0.7, k1: 4.0, k2: 2.5}
    return ControlAffineSystem(states=[th, om], f=f, g1=g1, g2=g2, h=h, parameters=params,
                               p0=3.0, alpha=alpha, name="pendulum",
                               domain={th: (-1.5, 1.5), om: (-3.0, 3.0)})


def chain3() -> ControlAffineSystem:
    """rho = 3 from w to h = x1, two references."""
    x1, x2, x3 = sp.symbols("x1 x2 x3", **R)
    a, b, c, d, kb, m = sp.symbols("a b c d kb m", **R)
    r1, r2 = sp.symbols("r1 r2", **R)
    f = [x2 + a * sp.sin(x1),
         x3 + b * x1 * x2**2 / (1 + x1**2) - c * sp.tanh(x2),
         -d * x3 * sp.sqrt(1 + x2**2) + sp.exp(-x1**2) * sp.cos(x3)
         + sp.log(2 + sp.sin(x1)) * x2**3 + (1 + x1**2)**sp.Rational(-3, 2)]
    g1 = [0, 0, kb * (1 + x1**2)]
    g2 = [0, 0, 1 / m]
    alpha = ((r1 - 6 * x1 - 11 * x2 - 6 * x3 + r2 * sp.cos(x1)) / (kb * (1 + x1**2))
             + sp.Abs(x3) * sp.sign(x2) / 2)
    params = {a: 0.8, b: 0.3, c: 1.2, d: 0.9, kb: 2.0, m: 1.5}
    return ControlAffineSystem(states=[x1, x2, x3], f=f, g1=g1, g2=g2, h=x1, parameters=params,
                               p0=4.0, alpha=alpha, references=[r1, r2], name="chain3")


def plain() -> ControlAffineSystem:
    """No controller."""
    x1, x2 = sp.symbols("x1 x2", **R)
    return ControlAffineSystem(states=[x1, x2], f=[x2, -sp.sin(x1)], g1=[0, 1], g2=[0, 1],
                               h=x1, p0=2.0, name="plain")


def duffing() -> ControlAffineSystem:
    return dobc_sym.load_model(ROOT / "examples" / "duffing.toml")


SYSTEMS = {"duffing": (duffing, 2), "pendulum": (pendulum, 1), "chain3": (chain3, 3)}


class Case:
    """A design, its Functions, random inputs and sympy reference outputs."""

    def __init__(self, key: str):
        make, rho = SYSTEMS[key]
        self.system = make()
        self.design = dobc_sym.derive(self.system)
        assert self.design.relative_degree == rho
        self.functions = to_casadi(self.design)
        self.inputs = self._inputs(np.random.default_rng(sum(map(ord, key))))
        self.reference = self._reference()

    def _inputs(self, rng) -> dict[str, np.ndarray]:
        s, d = self.system, self.design

        def box(lo, hi, rows):
            return rng.uniform(lo, hi, (rows, N_POINTS))

        x = np.vstack([rng.uniform(*s.domain.get(xi, (-1.5, 1.5)), N_POINTS)
                       for xi in s.states])
        params = np.array(d.default_params())[:, None] * box(0.8, 1.2, len(d.param_symbols))
        return {"x": x, "z": box(-2, 2, 1), "u": box(-2, 2, 1), "w": box(-2, 2, 1),
                "w_hat": box(-2, 2, 1), "r": box(-1, 1, len(s.references)), "params": params}

    def _reference(self) -> dict[str, dict[str, list]]:
        """The paper's quantities by sympy diff, directly from f, g1, g2, h (eqs. 3-8)."""
        s, d = self.system, self.design
        X = sp.Matrix(s.states)
        f, g1, g2 = (sp.Matrix(v) for v in (s.f, s.g1, s.g2))
        phi = s.h
        for _ in range(d.relative_degree - 1):
            phi = (sp.Matrix([phi]).jacobian(X) * f)[0]
        grad = sp.Matrix([phi]).jacobian(X)
        p0, z, u, w = d.p0_symbol, d.z_symbol, s.input, s.disturbance
        n = (grad * g2)[0]
        p = p0 * phi
        l = p0 * grad
        z_dot = -(l * g2)[0] * (z + p) - (l * (f + g1 * u))[0]
        w_hat = z + p
        out = {"observer_rhs": {"z_dot": [z_dot]}, "disturbance_estimate": {"w_hat": [w_hat]}}
        if s.alpha is not None:
            g0 = sp.cancel(g2[-1] / g1[-1])
            control = s.alpha - g0 * d.w_hat_symbol
            law = control.xreplace({d.w_hat_symbol: w_hat})
            out["control"] = {"u": [control]}
            out["closed_loop"] = {"x_dot": list(f + g1 * law + g2 * w),
                                  "z_dot": [z_dot.xreplace({u: law})]}
        self.n = n
        return out

    def symbols(self, name: str) -> list:
        s, d = self.system, self.design
        return {"x": list(s.states), "z": [d.z_symbol], "u": [s.input], "w": [s.disturbance],
                "w_hat": [d.w_hat_symbol], "r": list(s.references),
                "params": list(d.param_symbols)}[name]

    def expected(self, key: str, scale: bool = False) -> dict[str, np.ndarray]:
        """The reference values of each output of ``key`` (or of their ``magnitude``)."""
        in_names, _ = SIGNATURES[key]
        args = [sym for nm in in_names for sym in self.symbols(nm)]
        rows = [row for nm in in_names for row in self.inputs[nm]]
        out = {}
        for name, exprs in self.reference[key].items():
            if scale:
                exprs = [magnitude(e) for e in exprs]
            fn = sp.lambdify(args, exprs, modules="numpy")
            out[name] = np.vstack([np.broadcast_to(np.asarray(v, float), (N_POINTS,))
                                   for v in fn(*rows)])
        return out


_CASES: dict[str, Case] = {}


@pytest.fixture(params=sorted(SYSTEMS), scope="module")
def case(request) -> Case:
    if request.param not in _CASES:
        _CASES[request.param] = Case(request.param)
    return _CASES[request.param]


def evaluate(fn: ca.Function, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``fn`` at every column of the inputs (one call of fn.map)."""
    mapped = fn.map(N_POINTS)
    args = {fn.name_in(i): ca.DM(inputs[fn.name_in(i)].reshape(fn.size1_in(i), N_POINTS))
            for i in range(fn.n_in())}
    res = mapped(**args)
    return {k: np.array(v).reshape(-1, N_POINTS) for k, v in res.items()}


def assert_close(actual: np.ndarray, expected: np.ndarray, rtol: float = RTOL,
                 scale: np.ndarray | None = None) -> None:
    """|actual - expected| <= rtol * max(|expected|, scale) at every point."""
    assert actual.shape == expected.shape
    assert np.all(np.isfinite(expected))
    err = np.abs(actual - expected)
    size = np.abs(expected) if scale is None else np.maximum(np.abs(expected), scale)
    worst = np.max(err / np.maximum(size, 1e-300))
    assert worst <= rtol, f"relative error {worst:.3g} > {rtol:g}"


def magnitude(e: sp.Expr) -> sp.Expr:
    """The expression with every sum's terms made positive: the size of what a floating-point
    evaluation adds up.  A sum that cancels (Duffing's closed loop cancels f3*x1**3 ~ 6e4 down
    to ~0.1) cannot be evaluated more accurately than eps times this, in any order."""
    if e.is_Add or e.is_Mul:
        return e.func(*[magnitude(a) for a in e.args])
    if e.is_Pow and e.args[1].is_number:
        return sp.Pow(magnitude(e.args[0]), e.args[1])
    return sp.Abs(e)


# --------------------------------------------------------------------------- Functions

def test_signatures(case):
    d = case.design
    names = {"observer_rhs", "disturbance_estimate", "control", "closed_loop"}
    assert set(case.functions) == names
    sizes = {"x": len(d.system.states), "z": 1, "u": 1, "w": 1, "w_hat": 1,
             "r": len(d.system.references), "params": len(d.param_symbols),
             "z_dot": 1, "x_dot": len(d.system.states)}
    for key, fn in case.functions.items():
        ins, outs = SIGNATURES[key]
        assert fn.name() == f"{d.name}_{key}"
        assert fn.name_in() == list(ins) and fn.name_out() == list(outs)
        for i, nm in enumerate(ins):
            assert fn.size_in(i) == (sizes[nm], 1), (key, nm)
        for i, nm in enumerate(outs):
            assert fn.size_out(i) == (sizes[nm], 1), (key, nm)
        assert fn.is_a("SXFunction")
        assert not fn.has_free()
    assert dobc_sym.default_params(d) == d.default_params()
    assert len(d.default_params()) == len(d.param_symbols)
    assert d.param_symbols[-1] == d.p0_symbol


def test_every_function_agrees_with_sympy(case):
    """1e-12 relative to the value, or where a sum cancels, to the size of its terms."""
    for key, fn in case.functions.items():
        got = evaluate(fn, case.inputs)
        scales = case.expected(key, scale=True)
        for name, want in case.expected(key).items():
            assert_close(got[name], want, scale=scales[name])


def test_derivation_expressions_translate_exactly(case):
    """The translation of the Derivation's own z_dot/w_hat agrees with lambdify of them."""
    d = case.design
    for key, expr in (("observer_rhs", d.z_dot), ("disturbance_estimate", d.w_hat)):
        in_names, _ = SIGNATURES[key]
        args = [sym for nm in in_names for sym in case.symbols(nm)]
        rows = [row for nm in in_names for row in case.inputs[nm]]
        want = np.broadcast_to(sp.lambdify(args, expr, modules="numpy")(*rows), (N_POINTS,))
        got = evaluate(case.functions[key], case.inputs)[SIGNATURES[key][1][0]]
        assert_close(got, want[None, :])


def test_observer_error_dynamics(case):
    """Along closed_loop with a constant w, d/dt (w - w_hat) = -p0 n (w - w_hat)  (eq. 10)."""
    d, fns = case.design, case.functions
    cl, west = fns["closed_loop"], fns["disturbance_estimate"]
    x, z, r, w, params = cl.sx_in()
    x_dot, z_dot = cl(x, z, r, w, params)
    w_hat = west(x, z, params)
    w_hat_dot = ca.jtimes(w_hat, x, x_dot) + ca.jtimes(w_hat, z, z_dot)
    n = Translator({**dict(zip(d.system.states, ca.vertsplit(x))),
                    **dict(zip(d.param_symbols, ca.vertsplit(params)))})(case.n)
    rate = ca.Function("rate", [x, z, r, w, params],
                       [w_hat_dot, params[-1] * n * (w - w_hat)], cl.name_in(), ["a", "b"])
    got = evaluate(rate, case.inputs)
    scale = np.abs(got["b"]) + np.abs(got["a"]) + 1.0
    assert np.max(np.abs(got["a"] - got["b"]) / scale) < 1e-9


def test_duffing_hand_values():
    """Chen & Guo's Duffing oscillator with the paper's numbers, computed by hand."""
    design = dobc_sym.derive(duffing())
    fns = to_casadi(design)
    m, c, f1, f3, kt, k0, k1, p0 = design.default_params()
    assert [m, c, f1, f3, kt, k0, k1, p0] == [1.0, 5.0, 100.0, 500000.0, 1.0, 16.0, 99.0, 5.0]
    params = design.default_params()
    x1, x2, z, u, w, yd = 0.1, 0.2, 0.3, 0.4, 2.0, 0.05
    drift = (-c * x2 - f1 * x1 - f3 * x1**3) / m                       # -511
    z_dot = -p0 / m * (z + p0 * x2) - p0 * (drift + kt * u / m)
    assert z_dot == pytest.approx(2546.5, rel=1e-15)
    got = fns["observer_rhs"](x=[x1, x2], z=z, u=u, params=params)
    assert set(got) == {"z_dot"}
    assert float(got["z_dot"]) == pytest.approx(z_dot, rel=1e-14)
    w_hat = float(fns["disturbance_estimate"](x=[x1, x2], z=z, params=params)["w_hat"])
    assert w_hat == pytest.approx(z + p0 * x2, rel=1e-15)                # 1.3
    law = (m * (k1 * (yd - x1) - k0 * x2) / kt + (c * x2 + f1 * x1 + f3 * x1**3) / kt
           - w_hat / kt)                                               # eq. 14 and beta = -1/kt
    assert law == pytest.approx(501.55, rel=1e-14)
    got_u = float(fns["control"](x=[x1, x2], w_hat=w_hat, r=yd, params=params)["u"])
    assert got_u == pytest.approx(law, rel=1e-14)
    cl = fns["closed_loop"](x=[x1, x2], z=z, r=yd, w=w, params=params)
    x_dot = np.array(cl["x_dot"]).ravel()
    # Theorem 3 (eq. 12): the loop is the disturbance-free one driven by e = w - w_hat
    assert x_dot == pytest.approx([x2, -k1 * (x1 - yd) - k0 * x2 + (w - w_hat) / m], rel=1e-12)
    assert float(cl["z_dot"]) == pytest.approx(-p0 / m * w_hat - p0 * (drift + kt * law / m),
                                               rel=1e-12)
    assert float(cl["z_dot"]) == pytest.approx(40.75, rel=1e-12)


def test_no_controller():
    design = dobc_sym.derive(plain())
    fns = to_casadi(design)
    assert set(fns) == {"observer_rhs", "disturbance_estimate"}
    assert function(design, "observer_rhs").name() == "plain_observer_rhs"
    for name in ("control", "closed_loop"):
        with pytest.raises(DerivationError, match="^model has no controller: "):
            function(design, name)
    with pytest.raises(ModelError, match="unknown CasADi function"):
        function(design, "observer")
    files = generate_files(design, "casadi")
    assert sorted(files) == ["plain_disturbance_estimate.casadi", "plain_observer_rhs.casadi",
                             "plain_params.json"]
    doc = json.loads(files["plain_params.json"])
    assert doc["params"] == ["p0"] and doc["default_params"] == [2.0]


def test_bad_arguments():
    design = dobc_sym.derive(plain())
    with pytest.raises(ModelError, match="unknown target 'c'"):
        generate_files(design, "c")
    with pytest.raises(ModelError, match="expected a Derivation"):
        to_casadi(plain())


# --------------------------------------------------------------------------- files

def test_generated_files_are_deterministic(case):
    for target in ("casadi", "casadi-c"):
        assert generate_files(case.design, target) == generate_files(case.design, target)


def test_params_json(case):
    d = case.design
    files = generate_files(d, "casadi")
    name = d.name
    assert sorted(files) == sorted([f"{name}_{k}.casadi" for k in case.functions]
                                   + [f"{name}_params.json"])
    doc = json.loads(files[f"{name}_params.json"])
    assert doc["model"] == name
    assert doc["params"] == [s.name for s in d.param_symbols]
    assert doc["params"][-1] == "p0"
    assert doc["default_params"] == d.default_params()
    assert doc["states"] == [s.name for s in d.system.states]
    assert doc["references"] == [s.name for s in d.system.references]
    for key, fn in case.functions.items():
        sig = doc["functions"][key]
        assert [i["name"] for i in sig["inputs"]] == fn.name_in()
        assert [o["name"] for o in sig["outputs"]] == fn.name_out()


_LOADER = textwrap.dedent("""
    import json, sys
    import casadi, numpy as np
    folder, names = sys.argv[1], json.loads(sys.argv[2])
    data = np.load(folder + "/inputs.npz")
    out = {}
    for name in names:
        fn = casadi.Function.load(folder + "/" + name + ".casadi")
        args = {fn.name_in(i): casadi.DM(data[fn.name_in(i)]) for i in range(fn.n_in())}
        res = fn.map(data["x"].shape[1])(**args)
        assert sorted(res) == sorted(fn.name_out())
        for k, v in res.items():
            out[name + "." + k] = np.array(v)
    np.savez(folder + "/outputs.npz", **out)
    assert not any(m.split(".")[0] == "dobc_sym" for m in sys.modules), "dobc_sym imported"
    print("ok", fn.name())
""")


def test_saved_files_reload_without_dobc_sym(case, tmp_path):
    d = case.design
    for name, content in generate_files(d, "casadi").items():
        (tmp_path / name).write_bytes(content)
    np.savez(tmp_path / "inputs.npz", **case.inputs)
    names = [f"{d.name}_{k}" for k in case.functions]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, "-I", "-c", _LOADER, str(tmp_path), json.dumps(names)],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120,
                          check=False)
    assert proc.returncode == 0, proc.stderr
    loaded = np.load(tmp_path / "outputs.npz")
    for key, fn in case.functions.items():
        for out, value in evaluate(fn, case.inputs).items():
            again = loaded[f"{d.name}_{key}.{out}"].reshape(value.shape)
            assert np.array_equal(again, value), (key, out)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_casadi_c_compiles_strictly_and_agrees(case, tmp_path):
    d = case.design
    files = generate_files(d, "casadi-c")
    stem = f"{d.name}_casadi"
    assert sorted(files) == sorted([f"{stem}.c", f"{stem}.h", f"{d.name}_params.json"])
    for name, content in files.items():
        (tmp_path / name).write_bytes(content)
    header = files[f"{stem}.h"].decode()
    for key in case.functions:
        assert f"int {d.name}_{key}(" in header
    # -Wall -Werror as the issue asks, plus -Wextra -pedantic; CasADi's generated code leaves
    # unused parameters (iw, w, mem) in every function, hence -Wno-unused-parameter
    flags = ["-std=c99", "-Wall", "-Wextra", "-Wno-unused-parameter", "-pedantic", "-Werror",
             "-O2"]
    lib = tmp_path / f"lib{stem}.so"
    subprocess.run(["gcc", *flags, "-shared", "-fPIC", "-o", str(lib), f"{stem}.c", "-lm"],
                   cwd=tmp_path, check=True, capture_output=True, timeout=120)
    # the header is usable on its own by a C caller
    (tmp_path / "use.c").write_text(f'#include "{stem}.h"\nint main(void) {{ return 0; }}\n')
    subprocess.run(["gcc", *flags, "-fsyntax-only", "use.c"], cwd=tmp_path, check=True,
                   capture_output=True, timeout=60)
    for key, fn in case.functions.items():
        compiled = ca.external(fn.name(), str(lib))
        assert compiled.name_in() == fn.name_in() and compiled.name_out() == fn.name_out()
        want = evaluate(fn, case.inputs)
        got = evaluate(compiled, case.inputs)
        for out in want:
            assert_close(got[out], want[out], rtol=1e-13)


# --------------------------------------------------------------------------- the translator

X, Y = sp.symbols("x y", **R)


def translate_and_eval(expr, xs, ys):
    sx, sy = ca.SX.sym("x"), ca.SX.sym("y")
    out = Translator({X: sx, Y: sy})(expr)
    fn = ca.Function("f", [sx, sy], [out]).map(len(xs))
    return np.array(fn(xs, ys)).ravel()


def test_every_parser_function_and_constant():
    """Each function the model parser accepts, via the parser itself, against lambdify."""
    rng = np.random.default_rng(7)
    xs = rng.uniform(0.05, 0.95, 200)   # inside every function's domain (asin, acos, log)
    ys = rng.uniform(-2, 2, 200)
    names = {"x": X, "y": Y}
    arguments = {1: "(x)", 2: "(x, y)", 3: "(y, -0.5, 0.5)"}
    texts = [fn + arguments[spec.arity] for fn, spec in FUNCTIONS.items()]
    texts += [f"{fn}(-x)" for fn, spec in FUNCTIONS.items() if spec.arity == 1
              and fn not in ("log", "sqrt", "asin", "acos")]
    texts += [f"{c}*x + {c}" for c in CONSTANTS]
    texts += ["x**2", "x**3", "x**-1", "x**-3", "x**0.5", "x**1.5", "x**-0.5", "x**(5/2)",
              "x**(-7/2)", "x**(1/3)", "x**y", "x**1000", "y**2 - 3*y**3", "2**y", "E**y",
              "0.1*x - 3/7*y", "-x*y/(1 + x)", "(x - y)**2/(x + 2)**3", "-(x + y)**3",
              "sqrt(x)**3", "sign(y)*Abs(y)", "atan2(-y, x)", "-sin(-y)*cos(-y)"]
    for text in texts:
        expr = parse_expression(text, names)
        want = np.broadcast_to(sp.lambdify([X, Y], expr, modules="numpy")(xs, ys), xs.shape)
        got = translate_and_eval(expr, xs, ys)
        assert_close(got[None, :], np.asarray(want, float)[None, :], rtol=1e-13)


def test_sign_and_abs_at_zero():
    for expr, want in ((sp.sign(X), 0.0), (sp.Abs(X), 0.0)):
        assert translate_and_eval(expr, np.array([0.0]), np.array([0.5]))[0] == want, expr


@pytest.mark.parametrize("expr, kind", [
    (sp.gamma(X), "gamma"),
    (sp.Heaviside(X, 1), "Heaviside"),     # a value at 0 the table does not state
    (sp.floor(X), "floor"),                # not in the table of functions: no stage has it
    (sp.Function("q", real=True)(X), "q"),
    (sp.I * X, "complex|ImaginaryUnit"),
    (sp.Piecewise((X, X > 0), (0, True)), "Piecewise"),
    (sp.Mul._from_args([sp.zoo, X]), "zoo|ComplexInfinity|finite"),
    (sp.Add._from_args([sp.nan, X]), "not a finite"),
    (sp.Derivative(sp.Function("g")(X), X), "Derivative"),
    (X + sp.Symbol("other"), "symbol other is not an input"),
])
def test_untranslatable_nodes_raise(expr, kind):
    """A translation failure is a CodegenError (#21 item 6); for one release it is still a
    DerivationError too, as it was before, so that old ``except DerivationError`` catches it."""
    with pytest.raises(CodegenError, match=kind):
        Translator({X: ca.SX.sym("x")})(expr, "test quantity")
    try:
        Translator({X: ca.SX.sym("x")})(expr, "test quantity")
    except DerivationError as exc:
        assert isinstance(exc, CodegenError)
        assert str(exc).startswith("test quantity: ")
        assert "\n" not in str(exc)


def test_equal_subexpressions_are_translated_once_whatever_their_identity():
    """(xy + 1)·(xy + 1) with the two sums distinct but equal objects (sympy's cache hands back
    one object or two depending on what the process built before) is the Function of one
    shared sum: x, y, x·y, 1, +, sq, the output = 7 instructions either way (#21 item 7)."""
    a, b = (sp.Add._from_args([sp.Mul._from_args([X, Y]), sp.S.One]) for _ in range(2))
    assert a == b and a is not b
    x, y = ca.SX.sym("x"), ca.SX.sym("y")
    for e in (sp.Mul._from_args([a, b]), sp.Mul._from_args([a, a])):
        fn = ca.Function("f", [x, y], [Translator({X: x, Y: y})(e)])
        assert fn.n_instructions() == 7
        assert float(fn(2.0, 3.0)) == 49.0

def test_shared_graph_is_built_once():
    """A graph of 60 distinct nodes that is 2^60 nodes as a tree; and a 20 000 deep chain."""
    e = X
    for k in range(60):
        e = sp.Add._from_args([sp.Mul._from_args([e, e]), sp.Mul._from_args([sp.S.NegativeOne, e])])
    sx = ca.SX.sym("x")
    fn = ca.Function("f", [sx], [Translator({X: sx})(e)])
    assert fn.n_instructions() < 4 * 60 + 10
    deep = X
    for k in range(20_000):
        deep = sp.Add._from_args([sp.Mul._from_args([sp.Rational(1, 2), deep]), sp.sin(X)])
    fn = ca.Function("f", [sx], [Translator({X: sx})(deep)])
    want = np.sin(0.3) * 2  # the fixed point of d -> d/2 + sin x
    assert float(fn(0.3)) == pytest.approx(want, rel=1e-12)


def test_negations_do_not_cost_instructions():
    sx, sy = ca.SX.sym("x"), ca.SX.sym("y")
    neg = sp.S.NegativeOne
    # x*(-1)*y*(-1) + (-1)*sin(-x)  ==  x*y + sin(x)
    e = sp.Add._from_args([sp.Mul._from_args([X, neg, Y, neg]),
                           sp.Mul._from_args([neg, sp.sin(sp.Mul._from_args([neg, X]))])])
    fn = ca.Function("f", [sx, sy], [Translator({X: sx, Y: sy})(e)])
    ref = ca.Function("g", [sx, sy], [sx * sy + ca.sin(sx)])
    assert fn.n_instructions() == ref.n_instructions()
    assert float(fn(0.3, 0.7)) == pytest.approx(0.3 * 0.7 + np.sin(0.3), rel=1e-15)


_NEG = sp.S.NegativeOne
_MX = sp.Mul._from_args([_NEG, X])                              # -x, unevaluated
_SUM = sp.Add._from_args([_MX, sp.Mul._from_args([_NEG, Y])])   # -x - y, every term negative


@pytest.mark.parametrize("expr", [
    _MX, _SUM, sp.Mul._from_args([_SUM, _MX]), sp.Mul._from_args([_SUM, _MX, _MX]),
    *[sp.Pow(b, sp.Integer(k), evaluate=False) for b in (_MX, _SUM) for k in (-3, -2, -1, 2, 3)],
    sp.Pow(sp.Mul._from_args([_NEG, _SUM]), sp.Rational(3, 2), evaluate=False),
    sp.Pow(sp.Mul._from_args([_NEG, _SUM]), sp.Rational(-1, 2), evaluate=False),
    sp.Pow(sp.Mul._from_args([_NEG, _SUM]), sp.Rational(1, 3), evaluate=False),
    sp.Mul._from_args([X, sp.Pow(_SUM, sp.Integer(-3), evaluate=False), _MX]),
    sp.Mul._from_args([sp.Integer(-2), sp.Pow(_MX, sp.Rational(-1, 1), evaluate=False)]),
    *[fn(_MX, evaluate=False) for fn in (sp.sin, sp.cos, sp.tan, sp.atan, sp.sinh, sp.cosh,
                                         sp.tanh, sp.Abs, sp.sign, sp.exp)],
    *[fn(sp.Mul._from_args([sp.Rational(1, 4), _MX]), evaluate=False)
      for fn in (sp.asin, sp.acos)],
    sp.atan2(_MX, _SUM), sp.Add._from_args([sp.Integer(-3), _SUM, sp.Float(0.25)]),
])
def test_signs_carried_through_every_operation(expr):
    xs, ys = np.array([0.3, 1.7, 2.2]), np.array([0.9, 0.4, 0.05])
    got = translate_and_eval(expr, xs, ys)
    want = [float(expr.xreplace({X: sp.Float(a), Y: sp.Float(b)}).evalf(30))
            for a, b in zip(xs, ys)]
    assert got == pytest.approx(want, rel=1e-14)


def test_chain_benchmark_translates_fast_and_matches_native_jtimes():
    import time

    sys.path.insert(0, str(ROOT / "bench"))
    try:
        from support.chain import chain_system
    finally:
        sys.path.pop(0)
    n = 8
    design = dobc_sym.derive(chain_system(n))
    t = time.perf_counter()
    fns = to_casadi(design)
    assert time.perf_counter() - t < 2.0
    x = ca.SX.sym("x", n)
    xs = ca.vertsplit(x)
    f = ca.vertcat(*[xs[i + 1] + ca.sin(xs[i]) * (xs[i - 1] if i > 0 else 1)
                     for i in range(n - 1)], -sum(v**3 for v in xs))
    phi = x[0]
    for _ in range(n - 1):
        phi = ca.jtimes(phi, x, f)
    native = ca.Function("n", [x], [phi]).map(200)
    ours = ca.Function("o", [x], [Translator(dict(zip(design.system.states, xs)))(
        design.output_derivative)]).map(200)
    pts = np.random.default_rng(3).uniform(-1, 1, (n, 200))
    assert_close(np.array(ours(pts)), np.array(native(pts)), rtol=1e-11)
    assert set(fns) == {"observer_rhs", "disturbance_estimate"}


_leaf = st.sampled_from([X, Y, sp.Integer(2), sp.Integer(-3), sp.Rational(-1, 2),
                         sp.Float(0.75), sp.S.NegativeOne])


def _node(children):
    two = st.lists(children, min_size=2, max_size=4)
    return st.one_of(
        two.map(sp.Add._from_args), two.map(sp.Mul._from_args),
        st.tuples(children, st.sampled_from([-2, -1, 2, 3])).map(
            lambda t: sp.Pow(t[0], sp.Integer(t[1]), evaluate=False)),
        children.map(lambda c: sp.Mul._from_args([sp.S.NegativeOne, c])),
        children.map(sp.sin), children.map(sp.cos), children.map(sp.tanh),
        children.map(sp.Abs), children.map(sp.atan))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.recursive(_leaf, _node, max_leaves=10))
def test_unevaluated_graphs_property(expr):
    """Unevaluated Add/Mul (any order, -1 factors, nested sums) translate to the right value."""
    point = {X: sp.Float(0.6180339887, 30), Y: sp.Float(-1.3247179572, 30)}
    ref = expr.xreplace(point)  # rebuilds (and so evaluates) the unevaluated nodes
    try:
        value = complex(ref.evalf(40))
    except TypeError:
        assume(False)
    assume(value.imag == 0 and np.isfinite(value.real) and abs(value.real) < 1e8)
    got = translate_and_eval(expr, np.array([0.6180339887]), np.array([-1.3247179572]))[0]
    assert got == pytest.approx(value.real, rel=1e-9, abs=1e-9)


# ================================================================================ vector models
# The CasADi Functions and files of vector models (#14): the same four Functions with vector
# inputs and outputs, checked against the sympy design at a point (values by hand in comments).

ARM = EXAMPLES / "arm2_torques.toml"
POINT = dict(q1=0.3, q2=0.7, q1d=-0.4, q2d=1.1)


@pytest.fixture(scope="module")
def arm():
    return dobc_sym.derive(dobc_sym.load_model(ARM))


def _at(design, values):
    """The substitution of the design's parameters, P0's entries and ``values`` (by name)."""
    sub = dict(design.system.parameter_values)
    sub.update(zip(design.p0_symbol, design.p0))
    sub.update({design.symbols[k]: v for k, v in values.items()})   # z_k: the design's own
    return sub


def _float(exprs, sub):
    return np.array([float(sp.sympify(e).xreplace(sub)) for e in exprs])


def test_the_arm_functions_have_vector_signatures(arm):
    fns = to_casadi(arm)
    assert set(fns) == {"observer_rhs", "disturbance_estimate"}     # no [controller]
    rhs = fns["observer_rhs"]
    assert [rhs.name_in(i) for i in range(4)] == ["x", "z", "u", "params"]
    assert [rhs.size1_in(i) for i in range(4)] == [4, 2, 2, 9]      # 5 parameters + 4 of P0
    assert rhs.size1_out(0) == 2 and fns["disturbance_estimate"].size1_out(0) == 2


def test_observer_rhs_and_estimate_equal_the_sympy_design_at_a_point(arm):
    fns = to_casadi(arm)
    values = {**POINT, "z_1": 0.1, "z_2": -0.4, "tau1": 0.5, "tau2": -2.0}
    sub = _at(arm, values)
    x = [POINT[k] for k in ("q1", "q2", "q1d", "q2d")]
    p = arm.default_params()
    got = np.array(fns["observer_rhs"](x, [0.1, -0.4], [0.5, -2.0], p)).ravel()
    assert np.allclose(got, _float(arm.z_dot, sub), rtol=1e-12, atol=1e-12)
    # ŵ = z + P0 φ with φ = (q1d, q2d) and P0 = 20 I: (0.1 + 20·(−0.4), −0.4 + 20·1.1)
    est = np.array(fns["disturbance_estimate"](x, [0.1, -0.4], p)).ravel()
    assert np.allclose(est, [0.1 - 8.0, -0.4 + 22.0], rtol=0, atol=1e-12)


def test_a_non_diagonal_p0_is_read_from_params(arm):
    # params carries P0 row by row: with P0 = [[20, 1], [-2, 15]], ŵ_1 = z_1 + 20 q1d + q2d
    fns = to_casadi(arm)
    p = arm.default_params()[:5] + [20.0, 1.0, -2.0, 15.0]
    est = np.array(fns["disturbance_estimate"]([0, 0, -0.4, 1.1], [0, 0], p)).ravel()
    assert np.allclose(est, [20 * -0.4 + 1.1, -2 * -0.4 + 15 * 1.1], atol=1e-12)


def test_three_inputs_and_two_disturbances(write_model):
    # m = 3 inputs, q = 2 disturbances: u has 3 entries, z and w_hat 2 (test_derivation.py's model)
    text = THREE_INPUTS.replace("G2", '[["0", "0"], ["k", "0"], ["0", "0"], ["0", "1"]]')
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    rhs = to_casadi(d)["observer_rhs"]
    assert [rhs.size1_in(i) for i in range(4)] == [4, 2, 3, 5]
    # ż = −P0 D (z + p) − P0 L_(f+g1 u) φ with φ = (x2, x4), D = diag(k, 1), P0 = diag(4, k):
    # ż_1 = −4k (z_1 + 4 x2) − 4 (−x1 + u1 + u3), ż_2 = −k (z_2 + k x4) − k (−x3 + u2)
    x, z, u = [1.0, 0.5, -1.0, 2.0], [0.3, -0.2], [1.0, 2.0, 3.0]
    got = np.array(rhs(x, z, u, d.default_params())).ravel()
    k = 2.0
    want = [-4 * k * (0.3 + 4 * 0.5) - 4 * (-1.0 + 1.0 + 3.0),
            -k * (-0.2 + k * 2.0) - k * (1.0 + 2.0)]
    assert np.allclose(got, want, atol=1e-12)


def test_the_casadi_files_of_the_arm(arm, tmp_path):
    files = generate_files(arm, "casadi")
    assert sorted(files) == ["arm2_torques_disturbance_estimate.casadi",
                             "arm2_torques_observer_rhs.casadi", "arm2_torques_params.json"]
    doc = json.loads(files["arm2_torques_params.json"])
    assert doc["inputs"] == ["tau1", "tau2"] and doc["disturbances"] == ["d1", "d2"]
    assert "input" not in doc and "disturbance" not in doc
    assert doc["params"][5:] == ["p0_11", "p0_12", "p0_21", "p0_22"]
    assert doc["default_params"][5:] == [20.0, 0.0, 0.0, 20.0]
    assert doc["functions"]["observer_rhs"]["inputs"][2] == {"name": "u", "size": 2}
    path = tmp_path / "est.casadi"
    path.write_bytes(files["arm2_torques_disturbance_estimate.casadi"])
    est = ca.Function.load(str(path))
    assert np.allclose(np.array(est([0, 0, 1.0, 0], [1.0, 2.0], doc["default_params"])).ravel(),
                       [21.0, 2.0])


def test_generate_casadi_c_of_a_vector_model(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["generate", str(ARM), "--target", "casadi-c", "--out", str(out)]) == 0
    text = (out / "arm2_torques_casadi.c").read_text()
    assert "arm2_torques_observer_rhs" in text and "arm2_torques_disturbance_estimate" in text
