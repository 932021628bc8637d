"""A model's names belong to the model (#20 items 5, 7, 9, 10, 16): every name dobc-sym uses
for its own quantities (the observer's z, w_hat, p0 and their vector entries, the C's helper
locals) may be a state, a parameter, a reference or a definition, in a scalar and a vector
model, and is then the model's own in the control law, the observer, the JSON and the C.

The expected values are the hand derivations in each test's comment (chains of integrators
with g1 = g2, so rho, phi, n = D = I and the matched beta = -I are read off by hand), computed
from the formulas below, never from dobc-sym's output.
"""
from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import textwrap
from pathlib import Path

import pytest
import sympy as sp

import dobc_sym
from dobc_sym.errors import ModelError
from dobc_sym.model.parse import parse_expression
from dobc_sym.sim.scenario import scenario_for

GCC = shutil.which("gcc")
FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wconversion",
         "-Wshadow", "-Wdouble-promotion", "-Wstrict-prototypes", "-Wmissing-prototypes"]
needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc is not installed")

#: the names dobc-sym uses itself: the observer's (scalar and vector), the time, the C's
#: parameters, locals and helpers of every discretization (the rate names of the vector RK
#: steps, the low-pass pole's decay and ratio), and sympy's one-letter objects and constant E
INTERNAL = ["z", "w_hat", "p0", "t", "u_prev", "z_1", "z_2", "w_hat_1", "w_hat_2", "p0_11",
            "p0_12", "p0_21", "p0_22", "decay", "ratio", "neg_q", "decay_m1", "lam", "gain",
            "drift_sum", "innovation", "w_est", "n_bar", "phi_x", "stage1", "t1", "x", "p", "r",
            "s", "dt", "u", "flags", "sys", "acc", "w_new", "rate_z_new", "rate_0_new",
            "rate_u_new", "drift_0", "drift_u", "I", "S", "N", "O", "Q", "E"]
P0_GIVEN = 5.0                    # the scalar observer gain of every scalar model below


def _array(names) -> str:
    return "[" + ", ".join(f'"{n}"' for n in names) + "]"


def _sum(names, weights) -> str:
    return " + ".join(f"{w}*{n}" for n, w in zip(names, weights))


def _values(names, start: float = 0.1) -> list:
    """Distinct values 0.1, 0.2, ... (the weights and the state's coordinates)."""
    return [round(start * (i + 1), 10) for i in range(len(names))]


# ------------------------------------------------------------------ the models, by role

def scalar_model(role: str) -> tuple[str, dict]:
    """A scalar model with every internal name in ``role``, and what the hand derivation needs.

    Role state: x = the names, a chain x_i' = x_(i+1), x_n' = -(sum of x) + u + w, h = x_1:
    rho = n, phi = x_n, n(x) = 1, p = P x_n, w_hat = Z + P x_n,
    z_dot = -P (Z + P x_n) - P (-(sum x) + u); alpha = x_1 - 2 x_n + r1, u = alpha - w_hat.
    Other roles: x = (x1, x2), x1' = x2, x2' = -K x1 - x2 + u + w with K the weighted sum of
    the names (parameters or definitions of value k_i, or 0 for references), h = x1:
    phi = x2, p = P x2, z_dot = -P (Z + P x2) - P (-K x1 - x2 + u); alpha = K x1 + (sum of
    the references) - x1, u = alpha - w_hat.
    """
    ws = _values(INTERNAL)
    if role == "state":
        n = len(INTERNAL)
        f = [*INTERNAL[1:], "-(" + " + ".join(INTERNAL) + ")"]
        text = f"""
            name = "sn"
            states = {_array(INTERNAL)}
            input = "uin"
            disturbance = "win"
            [dynamics]
            f = {_array(f)}
            g1 = {_array(["0"] * (n - 1) + ["1"])}
            g2 = {_array(["0"] * (n - 1) + ["1"])}
            h = "{INTERNAL[0]}"
            [observer]
            p0 = {P0_GIVEN}
            [controller]
            references = ["r1"]
            alpha = "{INTERNAL[0]} - 2*{INTERNAL[-1]} + r1"
            """
        return textwrap.dedent(text), {"states": INTERNAL, "K": 0.0}
    table, refs, alpha, K = "", ["r1"], "r1 - x1", 0.0
    if role == "parameter":
        table = "[parameters]\n" + "\n".join(f"{n} = {w}" for n, w in zip(INTERNAL, ws))
    elif role == "definition":
        table = "[definitions]\n" + "\n".join(f'{n} = "{w}*x1"' for n, w in zip(INTERNAL, ws))
    if role in ("parameter", "definition"):
        K = sum(ws)
        k_expr = (" + ".join(INTERNAL) if role == "parameter" else " + ".join(INTERNAL))
        k_term = f"({k_expr})*x1" if role == "parameter" else f"({k_expr})"
        alpha = f"{k_term} + r1 - x1"
        f2 = f"-{k_term} - x2"
    else:
        refs = INTERNAL
        alpha = " + ".join(INTERNAL) + " - x1"
        f2 = "-x2"
    text = f"""
        name = "sn"
        states = ["x1", "x2"]
        input = "uin"
        disturbance = "win"
        {table}
        [dynamics]
        f = ["x2", "{f2}"]
        g1 = ["0", "1"]
        g2 = ["0", "1"]
        h = "x1"
        [observer]
        p0 = {P0_GIVEN}
        [controller]
        references = {_array(refs)}
        alpha = "{alpha}"
        """
    return textwrap.dedent(text).replace("\n        ", "\n"), {"states": ["x1", "x2"], "K": K,
                                                               "refs": refs}


def _scalar_expected(role: str, info: dict, x: list, z: float, u: float, wh: float, r: list):
    """(z_dot, w_hat, u) of the hand derivation of :func:`scalar_model`."""
    P = P0_GIVEN
    if role == "state":
        xn = x[-1]
        z_dot = -P * (z + P * xn) - P * (-sum(x) + u)
        return z_dot, z + P * xn, x[0] - 2 * xn + r[0] - wh
    K = info["K"]
    z_dot = -P * (z + P * x[1]) - P * (-K * x[0] - x[1] + u)
    return z_dot, z + P * x[1], K * x[0] + sum(r) - x[0] - wh


SCALAR_DRIVER = """
#include <stdio.h>
#include "sn_dobc.h"
int main(void) {
    sn_params p; sn_params_default(&p);
    double x[sn_NX], r[sn_NR], z = 0.125, zd = 0.0, u = 0.0, wh = 0.0;
    for (int i = 0; i < sn_NX; i++) x[i] = 0.1*(i + 1);
    for (int i = 0; i < sn_NR; i++) r[i] = 0.01*(i + 1);
    sn_observer_rhs(x, &z, 0.25, &p, &zd);
    printf("%.17g %.17g %.17g\\n", zd, sn_disturbance_estimate(x, &z, &p),
           sn_control(x, 0.5, r, &p));
    sn_state s; sn_init(&s, x, &p);
    int rc = sn_dobc_step(&s, x, r, 0.001, &p, &u, &wh);
    printf("%d %.17g %.17g\\n", rc, u, wh);
    return 0;
}
"""


def _compile_run_text(files: dict, folder: Path, name: str, driver: str,
                      flags=FLAGS) -> str:
    """What ``driver`` prints, compiled with the generated C (strict flags by default)."""
    folder.mkdir(parents=True, exist_ok=True)
    for fname, text in files.items():
        (folder / fname).write_bytes(text if isinstance(text, bytes) else text.encode())
    (folder / "driver.c").write_text(driver)
    res = subprocess.run([GCC, *flags, "-I", str(folder), str(folder / f"{name}_dobc.c"),
                          str(folder / "driver.c"), "-o", str(folder / "driver"), "-lm"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return subprocess.run([str(folder / "driver")], capture_output=True, text=True,
                          check=True).stdout


def _compile_and_run(files: dict, folder: Path, name: str, driver: str) -> list:
    """The driver's output as rows of numbers."""
    out = _compile_run_text(files, folder, name, driver)
    return [[float(v) for v in line.split()] for line in out.splitlines()]


def _c_rows(path: Path, name: str, driver: str, discretization: str, tmp_path: Path):
    """The driver's output rows for the model at ``path``, and the x and r it evaluates at
    (x_i = 0.1 i, r_i = 0.01 i, from 1)."""
    d = dobc_sym.derive(dobc_sym.load_model(path))
    files = dobc_sym.generate(d, "c", discretization=discretization)
    rows = _compile_and_run(files, tmp_path / "c", name, driver)
    x = [0.1 * (i + 1) for i in range(len(d.system.states))]
    return rows, x, [0.01 * (i + 1) for i in range(len(d.system.references))]


@needs_gcc
@pytest.mark.parametrize("discretization", ["lowpass", "rk4"])
@pytest.mark.parametrize("role", ["state", "parameter", "reference", "definition"])
def test_scalar_internal_names_in_every_role(role, discretization, write_model, tmp_path):
    text, info = scalar_model(role)
    rows, x, r = _c_rows(write_model(text), "sn", SCALAR_DRIVER, discretization, tmp_path)
    want = _scalar_expected(role, info, x, 0.125, 0.25, 0.5, r)
    assert rows[0] == pytest.approx(want, rel=1e-12, abs=1e-12)
    assert rows[1][0] == 0 and all(abs(v) < 1e6 for v in rows[1][1:])   # the step ran cleanly


@pytest.mark.parametrize("role", ["state", "parameter", "reference"])
def test_scalar_json_tells_the_internal_quantities_apart(role, write_model):
    # the control law read back from the JSON under its spellings is the hand-derived one
    text, info = scalar_model(role)
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    data = json.loads(d.to_json())
    assert data["internal_names"] == {"p0": "p0_", "z": "z_", "w_hat": "w_hat_"}
    names = {s.name: s for s in (*d.system.states, *d.system.parameters, *d.system.references,
                                 d.system.input)}
    P, Z, W = d.p0_symbol, d.z_symbol, d.w_hat_symbol
    back = {**names, "p0_": P, "z_": Z, "w_hat_": W}
    xs = [names[n] for n in info["states"]]
    r = [names[n] for n in info.get("refs", ["r1"])]
    if role == "state":
        u = xs[0] - 2 * xs[-1] + r[0] - W
        z_dot = -P * (Z + P * xs[-1]) - P * (-sum(xs) + d.system.input)
    else:
        K = sum(names[n] for n in INTERNAL) if role == "parameter" else 0
        u = K * xs[0] + sum(r) - xs[0] - W
        z_dot = -P * (Z + P * xs[1]) - P * (-K * xs[0] - xs[1] + d.system.input)
    assert sp.expand(parse_expression(data["control"], back) - u) == 0
    assert sp.expand(parse_expression(data["observer"]["z_dot"], back) - z_dot) == 0
    assert "w_hat_ is dobc-sym's w_hat (the model declares w_hat)" in d.to_text()


# ------------------------------------------------------------------ vector models

def vector_model(role: str) -> tuple[str, dict]:
    """A vector model (two inputs, two disturbances, g1 = g2) with every internal name in
    ``role``.

    Role state: two chains A = the first half of the names, B = the rest, each
    a_i' = a_(i+1), a_last' = -(sum of the chain) + u_k + w_k, h = (A_1, B_1): phi = (A_last,
    B_last), D = I, p = P0 phi, w_hat = z + P0 phi, z_dot = -P0 (z + P0 phi) - P0 (f_last + u);
    alpha = (A_1 - 2 A_last + r1, B_1 - 2 B_last), u = alpha - w_hat.
    Other roles: x = (x1, x2), x1' = -K x1 + u1 + w1, x2' = -x2 + u2 + w2, h = x: phi = x,
    z_dot = -P0 (z + P0 x) - P0 ((-K x1, -x2) + u); alpha = (K x1 + sum r - x1, -x2).
    P0 = [[10, 1], [0, 10]] given.
    """
    ws = _values(INTERNAL)
    P0 = "[[10.0, 1.0], [0.0, 10.0]]"
    if role == "state":
        half = len(INTERNAL) // 2
        A, B = INTERNAL[:half], INTERNAL[half:]
        f = [*A[1:], "-(" + " + ".join(A) + ")", *B[1:], "-(" + " + ".join(B) + ")"]
        col = lambda k: [["0", "0"]] * (len(A) - 1) + [["1", "0"]] + [["0", "0"]] * (  # noqa
            len(B) - 1) + [["0", "1"]]
        g = "[" + ", ".join(_array(row) for row in col(0)) + "]"
        text = f"""
            name = "vn"
            states = {_array(INTERNAL)}
            inputs = ["u1", "u2"]
            disturbances = ["w1", "w2"]
            [dynamics]
            f = {_array(f)}
            g1 = {g}
            g2 = {g}
            h = ["{A[0]}", "{B[0]}"]
            [observer]
            p0 = {P0}
            [controller]
            references = ["r1"]
            alpha = ["{A[0]} - 2*{A[-1]} + r1", "{B[0]} - 2*{B[-1]}"]
            """
        return textwrap.dedent(text), {"A": A, "B": B}
    table, refs, K = "", ["r1"], 0.0
    if role == "parameter":
        table = "[parameters]\n" + "\n".join(f"{n} = {w}" for n, w in zip(INTERNAL, ws))
        k_term = "(" + " + ".join(INTERNAL) + ")*x1"
    elif role == "definition":
        table = "[definitions]\n" + "\n".join(f'{n} = "{w}*x1"' for n, w in zip(INTERNAL, ws))
        k_term = "(" + " + ".join(INTERNAL) + ")"
    else:
        refs, k_term = INTERNAL, "0"
    if role != "reference":
        K = sum(ws)
    text = f"""
        name = "vn"
        states = ["x1", "x2"]
        inputs = ["u1", "u2"]
        disturbances = ["w1", "w2"]
        {table}
        [dynamics]
        f = ["-{k_term}", "-x2"]
        g1 = [["1", "0"], ["0", "1"]]
        g2 = [["1", "0"], ["0", "1"]]
        h = ["x1", "x2"]
        [observer]
        p0 = {P0}
        [controller]
        references = {_array(refs)}
        alpha = ["{k_term} + {' + '.join(refs)} - x1", "-x2"]
        """
    return textwrap.dedent(text).replace("\n        ", "\n"), {"K": K, "refs": refs}


VECTOR_DRIVER = """
#include <stdio.h>
#include "vn_dobc.h"
int main(void) {
    vn_params p; vn_params_default(&p);
    double x[vn_NX], r[vn_NR], z[2] = {0.125, -0.25}, zd[2], wh[2] = {0.5, -0.75}, w[2], u[2];
    const double uu[2] = {0.25, 0.375};
    for (int i = 0; i < vn_NX; i++) x[i] = 0.1*(i + 1);
    for (int i = 0; i < vn_NR; i++) r[i] = 0.01*(i + 1);
    vn_observer_rhs(x, z, uu, &p, zd);
    vn_disturbance_estimate(x, z, &p, w);
    vn_control(x, wh, r, &p, u);
    printf("%.17g %.17g %.17g %.17g %.17g %.17g\\n", zd[0], zd[1], w[0], w[1], u[0], u[1]);
    vn_state s; vn_init(&s, x, &p);
    int rc = vn_dobc_step(&s, x, r, 0.001, &p, u, w);
    printf("%d %.17g %.17g\\n", rc, u[0], w[0]);
    return 0;
}
"""


def _vector_expected(role: str, info: dict, x: list, r: list) -> list:
    """(z_dot, w_hat, u) of the hand derivation of :func:`vector_model` at the driver's
    point: z = (0.125, -0.25), u = (0.25, 0.375), w_hat = (0.5, -0.75)."""
    P = [[10.0, 1.0], [0.0, 10.0]]
    z, uu, wh = [0.125, -0.25], [0.25, 0.375], [0.5, -0.75]
    mul = lambda v: [P[0][0] * v[0] + P[0][1] * v[1], P[1][0] * v[0] + P[1][1] * v[1]]  # noqa
    if role == "state":
        na = len(info["A"])
        A, B = x[:na], x[na:]
        phi, f_last = [A[-1], B[-1]], [-sum(A), -sum(B)]
        alpha = [A[0] - 2 * A[-1] + r[0], B[0] - 2 * B[-1]]
    else:
        K = info["K"]
        phi, f_last = [x[0], x[1]], [-K * x[0], -x[1]]
        alpha = [K * x[0] + sum(r) - x[0], -x[1]]
    pz = mul(phi)
    a = mul([z[0] + pz[0], z[1] + pz[1]])
    b = mul([f_last[0] + uu[0], f_last[1] + uu[1]])
    return [-a[0] - b[0], -a[1] - b[1], z[0] + pz[0], z[1] + pz[1],
            alpha[0] - wh[0], alpha[1] - wh[1]]


@needs_gcc
@pytest.mark.parametrize("discretization", ["lowpass", "rk4"])
@pytest.mark.parametrize("role", ["state", "parameter", "reference", "definition"])
def test_vector_internal_names_in_every_role(role, discretization, write_model, tmp_path):
    text, info = vector_model(role)
    rows, x, r = _c_rows(write_model(text), "vn", VECTOR_DRIVER, discretization, tmp_path)
    assert rows[0] == pytest.approx(_vector_expected(role, info, x, r), rel=1e-12, abs=1e-12)
    assert rows[1][0] == 0 and all(abs(v) < 1e6 for v in rows[1][1:])


# ------------------------------------------------------------------ the reproducers

REPRO = Path("/work/shared/repro/round3")
STATE_W_HAT_1 = """
name = "v2"
states = ["w_hat_1", "x2", "x3", "x4"]
inputs = ["u1", "u2"]
disturbances = ["d1", "d2"]
[parameters]
a = 2.0
b = 0.5
[dynamics]
f = ["x3", "x4", "-a*w_hat_1 + b*x3*x4", "-a*x2 - sin(w_hat_1)"]
g1 = [["0", "0"], ["0", "0"], ["1", "0"], ["b", "1"]]
g2 = [["0", "0"], ["0", "0"], ["1", "0"], ["b", "1"]]
h = ["w_hat_1", "x2"]
[observer]
P0 = [[10.0, 0.0], [0.0, 10.0]]
disturbance_rate = 1.0
[domain]
w_hat_1 = [-1.0, 1.0]
x2 = [-1.0, 1.0]
x3 = [-2.0, 2.0]
x4 = [-2.0, 2.0]
[controller]
references = ["r1"]
alpha = ["r1 - 2*w_hat_1", "-x2"]
"""


def test_a_state_named_w_hat_1_stays_the_state(write_model):
    # g1 = g2: G0 = I, beta = -I, so u = alpha - w_hat: u_1 = r1 - 2 s - ŵ_1 with s the state
    d = dobc_sym.derive(dobc_sym.load_model(write_model(STATE_W_HAT_1)))
    s = d.system.states[0]
    r1 = d.system.references[0]
    W1, W2 = d.w_hat_symbol
    assert s != W1 and s.name == W1.name == "w_hat_1"
    assert sp.expand(d.control[0] - (r1 - 2 * s - W1)) == 0
    data = json.loads(d.to_json())
    back = {"w_hat_1": s, "r1": r1, "x2": d.system.states[1], "w_hat_1_": W1, "w_hat_2": W2}
    assert sp.expand(parse_expression(data["control"][0], back) - (r1 - 2 * s - W1)) == 0
    assert data["internal_names"] == {"w_hat_1": "w_hat_1_"}
    assert data["p0_symbols"] == [["p0_11", "p0_12"], ["p0_21", "p0_22"]]


@needs_gcc
def test_a_state_named_w_hat_1_in_the_c(write_model, tmp_path):
    # u_1 = r1 - 2 x_1 - ŵ_1: at x_1 = 0.1 k and ŵ = 0 it is -0.2 k, at x = 0, ŵ_1 = 1 it is -1
    # (the merged law read the estimate for the state: -0.1 k and -2)
    d = dobc_sym.derive(dobc_sym.load_model(write_model(STATE_W_HAT_1)))
    driver = (REPRO / "vec_w_hat_drv.c").read_text() if (REPRO / "vec_w_hat_drv.c").exists() \
        else None
    if driver is None:
        pytest.skip("the reproducer driver is not available")
    # the reproducer's driver, as its author compiled it (not for the strict flags)
    out = _compile_run_text(dobc_sym.generate(d, "c"), tmp_path, "v2", driver,
                            flags=["-std=c99", "-Wall", "-Werror"])
    assert "u = (-0.2, " in out and "x1=0 w_hat=(1,0): u = (-1, " in out


@pytest.mark.parametrize("name", ["decay", "ratio"])
def test_parameters_named_like_the_lowpass_helpers(name, write_model, tmp_path):
    # #20 item 7: generate failed with "the lowpass step does not define neg_q once"
    text = textwrap.dedent(f"""
        name = "dut"
        states = ["qa", "qb"]
        input = "uu"
        disturbance = "ww"
        [parameters]
        {name} = 1.5
        [dynamics]
        f = ["qb", "-qa/{name}"]
        g1 = ["0", "1/{name}"]
        g2 = ["0", "1/{name}"]
        h = "qa"
        [observer]
        p0 = 5.0
        [controller]
        references = ["rr"]
        alpha = "{name}*(rr - qa) + qa"
        """)
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    files = dobc_sym.generate(d, "c", discretization="lowpass")
    c = files["dut_dobc.c"].decode()
    assert f"const double {name}_ = p->{name};" in c and f"double {name} = s->{name};" in c


# ------------------------------------------------------------------ the other edges

def test_the_cache_keeps_internal_and_model_symbols_apart(write_model, tmp_path):
    text, _ = scalar_model("state")
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    path = tmp_path / "d.json"
    d.save(path)
    back = dobc_sym.load_design(d.system, path)
    assert back.control == d.control and back.z_dot == d.z_dot
    assert back.w_hat_symbol in back.control.free_symbols
    # z_dot = -P (Z + P x_n) - P (-(sum x) + u): the internal z and the state named z both
    assert {back.z_symbol, d.system.states[0], back.p0_symbol, d.system.states[2]} <= \
        back.z_dot.free_symbols
    assert dobc_sym.generate(back, "c") == dobc_sym.generate(d, "c")


def test_vector_cache_round_trips_a_state_named_w_hat_1(write_model, tmp_path):
    d = dobc_sym.derive(dobc_sym.load_model(write_model(STATE_W_HAT_1)))
    d.save(tmp_path / "d.json")
    back = dobc_sym.load_design(d.system, tmp_path / "d.json")
    assert back.control == d.control and back.w_hat == d.w_hat
    # u_1 = r1 - 2 s - ŵ_1 reads both: the state s and the estimate, two objects
    both = {d.system.states[0], back.w_hat_symbol[0]}
    assert len(both) == 2 and both <= back.control[0].free_symbols


def test_symbols_reach_the_internal_quantities_by_name():
    # README: d.symbols["p0"] is the gain in the formulas; p = p0 L_f^(rho-1) h (eq. 6) and
    # for the Duffing example L_f h = x2, so p with p0 = 3 is 3 x2
    d = dobc_sym.derive(dobc_sym.load_model(Path(__file__).parents[1] / "examples" /
                                            "duffing.toml"))
    x2 = d.symbols["x2"]
    assert d.p.subs(d.symbols["p0"], 3) == 3 * x2
    assert d.p.subs({d.symbols["p0"]: 3}) == 3 * x2
    # the README's second line: z_dot = -p0 n (z + p) - p0 drift with n = 1/m (Duffing:
    # x2' = (-c x2 - f1 x1 - f3 x1^3 + kt u + w)/m): at p0 = 3, z = 0 it is
    # -3 (3 x2)/m - 3 (-c x2 - f1 x1 - f3 x1^3 + kt u)/m
    m, c, f1, f3, kt, x1, u = (d.symbols[k] for k in ("m", "c", "f1", "f3", "kt", "x1", "u"))
    want = -3 * (3 * x2) / m - 3 * (-c * x2 - f1 * x1 - f3 * x1 ** 3 + kt * u) / m
    assert sp.simplify(d.z_dot.subs({d.symbols["p0"]: 3, d.symbols["z"]: 0}) - want) == 0
    assert d.symbols["z"] is d.z_symbol and d.symbols["w_hat"] is d.w_hat_symbol
    # a plain Symbol named p0 is another object: it reaches nothing
    assert d.p.subs(sp.Symbol("p0", real=True), 3) == d.p


def test_symbols_under_their_printed_spelling(write_model):
    text, _ = scalar_model("state")
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    assert d.symbols["z"] == d.system.states[0] and d.symbols["z_"] is d.z_symbol
    assert d.symbols["p0_"] is d.p0_symbol and d.symbols["w_hat_"] is d.w_hat_symbol


def test_a_design_symbol_is_not_a_model_symbol():
    d = dobc_sym.derive(dobc_sym.load_model(Path(__file__).parents[1] / "examples" /
                                            "duffing.toml"))
    x1 = sp.Symbol("x1", real=True)
    with pytest.raises(ModelError, match="quantity of a dobc-sym design"):
        dobc_sym.ControlAffineSystem(states=(x1, d.symbols["z"]), f=(d.symbols["z"], -x1),
                                     g1=(0, 1), g2=(0, 1), h=x1, p0=1)


def test_the_constant_e_and_a_parameter_e(write_model):
    # Young's modulus E is the model's: x2' = -E x1 + e x2 with the number e = exp(1)
    text = textwrap.dedent("""
        name = "beam"
        states = ["x1", "x2"]
        input = "u"
        disturbance = "w"
        [parameters]
        E = 200.0
        [dynamics]
        f = ["x2", "-E*x1 + exp(1)*x2"]
        g1 = ["0", "1"]
        g2 = ["0", "1"]
        h = "x1"
        [observer]
        p0 = 2.0
        """)
    s = dobc_sym.load_model(write_model(text))
    E, x1, x2 = s.parameters and next(iter(s.parameters)), *s.states
    assert s.f[1] == -E * x1 + sp.E * x2
    d = dobc_sym.derive(s)
    # drift L_(f+g1 u) x2 = -E x1 + e x2 + u: the JSON writes the number e as exp(1)
    z_dot = json.loads(d.to_json())["observer"]["z_dot"]
    assert "exp(1)" in z_dot
    back = parse_expression(z_dot, {"E": E, "x1": x1, "x2": x2, "u": s.input,
                                    "p0": d.p0_symbol, "z": d.z_symbol})
    P, Z = d.p0_symbol, d.z_symbol
    assert sp.expand(back - (-P * (Z + P * x2) - P * (-E * x1 + sp.E * x2 + s.input))) == 0


def test_names_engineers_write_are_accepted(write_model):
    text = textwrap.dedent("""
        name = "quad"
        states = ["z", "vz"]
        input = "T"
        disturbance = "w"
        [parameters]
        I = 2.0
        S = 1.0
        N = 1.0
        O = 1.0
        Q = 1.0
        [dynamics]
        f = ["vz", "-(S + N + O + Q)*z"]
        g1 = ["0", "1/I"]
        g2 = ["0", "1/I"]
        h = "z"
        [observer]
        p0 = 2.0
        """)
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    z, vz = d.system.states
    assert z != d.z_symbol and d.p == d.p0_symbol * vz
    assert d.n == 1 / next(iter(d.system.parameters))


def test_a_function_name_is_refused_with_the_reason(write_model):
    text, _ = scalar_model("parameter")
    with pytest.raises(ModelError, match="'sin' is the name of a function .* ambiguous"):
        dobc_sym.load_model(write_model(text.replace("[parameters]\n", "[parameters]\nsin = 1\n")))


def test_a_parameter_t_makes_t_ambiguous_in_the_scenario(write_model):
    text, _ = scalar_model("parameter")         # declares a parameter t
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    with pytest.raises(ModelError, match="'t' is ambiguous"):
        scenario_for(d, None, {"disturbance": "sin(t)"})
    decay = next(p for p in d.system.parameters if p.name == "decay")
    assert scenario_for(d, None, {"disturbance": "2*decay"}).disturbance.expression == 2 * decay


def test_python_control_keeps_a_parameter_p0_apart(write_model):
    pytest.importorskip("control")
    text, _ = scalar_model("parameter")
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    blocks = dobc_sym.to_control(d)
    assert blocks.plant.params["p0"] == 0.3 and blocks.plant.params["p0_"] == P0_GIVEN


@needs_gcc
def test_the_fmu_names_the_model_parameters_and_its_own_apart(write_model):
    # the model's p0 = 0.3 (the third weight) and the observer gain p0 = 5, renamed p0_
    import io
    import xml.etree.ElementTree as ET
    import zipfile
    text, _ = scalar_model("parameter")
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    fmu = dobc_sym.generate(d, "fmu")
    blob = next(v for k, v in fmu.items() if k.endswith(".fmu"))
    xml = zipfile.ZipFile(io.BytesIO(blob)).read("modelDescription.xml")
    rows = list(ET.fromstring(xml).iter("ScalarVariable"))
    starts = {v.get("name"): float(v[0].get("start")) for v in rows
              if v.get("causality") == "parameter"}
    # the model's parameter w_hat stays a parameter; the estimate output is w_hat_
    assert "w_hat_" in [v.get("name") for v in rows if v.get("causality") == "output"]
    assert starts["p0"] == 0.3 and starts["p0_"] == P0_GIVEN and starts["decay"] == 1.4


SMALL_SCALAR = """
name = "sz"
states = ["z", "w_hat"]
input = "u"
disturbance = "w"
[dynamics]
f = ["w_hat", "-z - w_hat"]
g1 = ["0", "1"]
g2 = ["0", "1"]
h = "z"
[observer]
p0 = 4.0
[controller]
references = ["r"]
alpha = "r - z"
"""


def test_the_csv_keeps_states_named_z_and_w_hat_apart(write_model):
    # the states' columns keep their names; the observer's z and w_hat take z_ and w_hat_.
    # The observer starts at w_hat(0) = 0 (z(0) = -p(x0) = -4 w_hat(x0)), the state w_hat at 0.5
    d = dobc_sym.derive(dobc_sym.load_model(write_model(SMALL_SCALAR)))
    res = dobc_sym.simulate(d, t_final=0.1, dt=0.05, x0=[0.0, 0.5], disturbance="0")
    cols = res.columns()
    assert list(cols)[:8] == ["t", "w", "z_dobc", "w_hat_dobc", "z__dobc", "w_hat__dobc",
                              "u_dobc", "error_dobc"]
    assert cols["w_hat_dobc"][0] == 0.5 and cols["w_hat__dobc"][0] == 0.0
    assert cols["z__dobc"][0] == pytest.approx(-4 * 0.5)


SMALL_VECTOR = """
name = "vz"
states = ["z_1", "x2"]
inputs = ["u1", "u2"]
disturbances = ["t", "w2"]
[dynamics]
f = ["-z_1", "-x2"]
g1 = [["1", "0"], ["0", "1"]]
g2 = [["1", "0"], ["0", "1"]]
h = ["z_1", "x2"]
[observer]
p0 = [[10.0, 0.0], [0.0, 10.0]]
[controller]
alpha = ["-z_1", "-x2"]
"""


def test_the_vector_csv_keeps_a_disturbance_named_t_and_a_state_z_1(write_model):
    # time is t_ beside the disturbance t; the observer's z_1 is z_1_ beside the state z_1
    d = dobc_sym.derive(dobc_sym.load_model(write_model(SMALL_VECTOR)))
    cols = dobc_sym.simulate(d, t_final=0.1, dt=0.05, x0=[0.25, 0.0]).columns()
    assert list(cols)[:3] == ["t_", "t", "w2"]
    assert cols["t_"].tolist() == [0.0, 0.05, 0.1]
    assert cols["z_1_dobc"][0] == 0.25 and cols["z_1__dobc"][0] == pytest.approx(-10 * 0.25)
    assert "t_hat_dobc" in cols and "error_1_dobc" in cols


def test_inputs_named_like_p0_jk_and_z_k(write_model):
    # #20 item 16: inputs named p0_11 and z_1 were refused. With g1 = I, h = x and P0 given,
    # z_dot_1 = -(P0 (z + P0 x))_1 - (P0 (f + u))_1: it reads the input p0_11 and P0's p0_11
    text = SMALL_VECTOR.replace('inputs = ["u1", "u2"]', 'inputs = ["p0_11", "z_2"]')
    d = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    u1, u2 = d.system.inputs
    P11 = d.p0_symbol[0, 0]
    assert u1 != P11 and {u1, P11} <= d.z_dot[0].free_symbols
    assert {u2, d.z_symbol[1]} <= d.z_dot[1].free_symbols and u2 != d.z_symbol[1]


@pytest.mark.parametrize("params, taken, want", [
    # the model's p0 and p0_ take the gain's first two spellings: it is p0__ (as in the C)
    ({"p0": 2.0, "p0_": 3.0}, "p0*x1 + p0_*x2", ["p0", "p0_", "p0__"]),
    # a vector model's parameter p0_11 takes P0[0][0]'s name: p0_11_, the others keep theirs
    ({"p0_11": 1.0}, "p0_11*x1", ["p0_11", "p0_11_", "p0_12", "p0_21", "p0_22"]),
])
def test_casadi_params_json_spells_the_gain_as_the_c_does(params, taken, want, write_model,
                                                          tmp_path):
    # audit finding 3: params.json had "p0" twice (s.name instead of the printed name)
    vector = "p0_11" in params
    rows = "\n".join(f"{k} = {v}" for k, v in params.items())
    head = ('states = ["x1", "x2"]\ninputs = ["u1", "u2"]\ndisturbances = ["d1", "d2"]\n'
            if vector else 'states = ["x1", "x2"]\n')
    gains = ('g1 = [["1", "0"], ["0", "1"]]\ng2 = [["1", "0"], ["0", "1"]]\nh = ["x1", "x2"]\n'
             '[observer]\nP0 = 5.0\n' if vector else
             'g1 = ["0", "1"]\ng2 = ["0", "1"]\nh = "x1"\n[observer]\np0 = 5.0\n')
    f = f'["-x1 + {taken}", "-x2"]' if vector else f'["x2", "-x1 - {taken}"]'
    path = write_model(f'name = "pp"\n{head}[parameters]\n{rows}\n[dynamics]\nf = {f}\n{gains}')
    d = dobc_sym.derive(dobc_sym.load_model(path))
    files = dobc_sym.generate(d, "casadi")
    assert json.loads(files["pp_params.json"])["params"] == want
    header = dobc_sym.generate(d, "c")["pp_dobc.h"].decode()
    assert [n for n in want if f"double {n};" in header] == want


def test_messages_print_e_and_pi_apart_from_parameters_named_e_and_pi(write_model):
    # audit finding 4: with parameters E = 1 and pi = 2, n = E + e x1 + pi_const x2 was said as
    # "E + E*x1 + pi*x2"; it reads as written now.  By hand n(0, 0) = 1 and
    # n(-0.5, 0) = 1 - e/2 = -0.359141
    text = """
        states = ["x1", "x2"]
        [parameters]
        E = 1.0
        pi = 2.0
        [dynamics]
        f = ["x2", "-x1"]
        g1 = ["0", "1"]
        g2 = ["0", "E + exp(1)*x1 + acos(-1)*x2"]
        h = "x1"
        [observer]
        p0 = 3.0
        [domain]
        x1 = [-1, 1]
        x2 = [-1, 1]
        """
    with pytest.raises(dobc_sym.DerivationError) as info:
        dobc_sym.derive(dobc_sym.load_model(write_model(textwrap.dedent(text))))
    assert f"n(x) = E + acos(-1)*x2 + exp(1)*x1 changes sign over the domain: 1 at x1 = 0, " \
           f"x2 = 0 and {1 - math.e / 2:.6g} at x1 = -0.5, x2 = 0" in str(info.value)


def test_a_step_and_a_jacobian_are_said_with_exp_1_beside_a_parameter_e(write_model):
    # a step at x1 = e in h's chain (f[0] = x2 + step(x1 - e)), and the zero dynamics' exact
    # test meeting d(e sin x1)/dx1 = e cos 0 = e at the equilibrium: both print e as exp(1)
    head = 'states = ["x1", "x2", "x3"]\n[parameters]\nE = 2.0\n[dynamics]\n'
    tail = 'g1 = ["0", "1", "0"]\ng2 = ["0", "1", "0"]\nh = "x1"\n[observer]\np0 = 3.0\n'
    step = write_model(head + 'f = ["x2 + step(x1 - exp(1))", "-x1", "-x3"]\n' + tail, "s.toml")
    with pytest.raises(dobc_sym.DerivationError, match=re.escape(
            "differentiates Heaviside(-exp(1) + x1): a step has no derivative")):
        dobc_sym.derive(dobc_sym.load_model(step))
    jac = write_model(head + 'f = ["x2", "-E*x1", "-x3 + exp(1)*sin(x1)"]\n' + tail
                      + '[controller]\nreferences = ["yd"]\nalpha = "E*x1 - (x1 - yd) - x2"\n',
                      "j.toml")
    d = dobc_sym.derive(dobc_sym.load_model(jac))
    assert "the Jacobian of f + g1 u = exp(1) is not a rational number" in \
        d.zero_dynamics["reason"]
