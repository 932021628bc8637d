"""The C target of an exosystem observer (#22 item 4): every discretization compiled under
the tests' strict flags and run on the samples of the Python sampled simulation, which must
agree with it to 1e-12 (the C and dobc_sym.simulate_sampled run the same update,
dobc_sym.design.exo_discrete); and through it with the continuous observer to first order.

duffing_harmonic.toml (tests/test_exosystem_discrete.py): ω = 2, poles −5, −5, K = [10, 21/2],
n = 1; with w = 10 sin 2t the continuous observer's error is 20 t e^{−5t}.
"""
import math
import subprocess
import re
import textwrap
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.model.toml import model_from_dict
from support.compilers import GCC, SANITIZE, STRICT, needs_gcc, sanitizer_env
from test_exosystem_design import harmonic, ramp  # noqa: F401 (the derived examples)

pytestmark = needs_gcc


def _driver(name: str, vector: bool) -> str:
    """Reads "x[0..NX) u[0..NU) dt" per line (the first line: x0 only), runs init then
    observer_update per line, prints "flags w_hat[0..NW) xi_hat[0..NS)"; then, for the last
    line, dobc_step from the state before it with r = 0, printing "u"."""
    u_arg = "u" if vector else "u[0]"
    w_out = "w" if vector else "&w[0]"
    return textwrap.dedent(f"""
        #include <stdio.h>
        #include "{name}_dobc.h"
        int main(void)
        {{
            {name}_params p;
            {name}_state s, before;
            double x[{name}_NX], u[{name}_NU], w[{name}_NW], xi[{name}_NS], dt;
            double r[{name}_NR > 0 ? {name}_NR : 1] = {{0.0}};
            {name}_params_default(&p);
            for (int i = 0; i < {name}_NX; ++i) {{
                if (scanf("%lf", &x[i]) != 1) return 1;
            }}
            {name}_init(&s, x, &p);
            for (;;) {{
                for (int i = 0; i < {name}_NX; ++i) {{
                    if (scanf("%lf", &x[i]) != 1) goto done;
                }}
                for (int k = 0; k < {name}_NU; ++k) {{
                    if (scanf("%lf", &u[k]) != 1) return 1;
                }}
                if (scanf("%lf", &dt) != 1) return 1;
                before = s;
                int flags = {name}_observer_update(&s, x, {u_arg}, dt, &p, {w_out}, xi);
                printf("%d", flags);
                for (int k = 0; k < {name}_NW; ++k) printf(" %.17g", w[k]);
                for (int i = 0; i < {name}_NS; ++i) printf(" %.17g", xi[i]);
                printf("\\n");
            }}
        done:
            s = before;
            for (int k = 0; k < {name}_NU; ++k) s.u[k] = u[k];
            {name}_dobc_step(&s, x, r, dt, &p, {"u" if vector else "&u[0]"}, {w_out}, xi);
            printf("u %.17g\\n", u[0]);
            return 0;
        }}
    """)


def _build(design, method: str, folder: Path, flags=STRICT) -> Path:
    files = dobc_sym.generate(design, "c", discretization=method)
    folder.mkdir(parents=True, exist_ok=True)
    for fname, text in files.items():
        (folder / fname).write_bytes(text if isinstance(text, bytes) else text.encode())
    name = design.system.name
    (folder / "driver.c").write_text(_driver(name, bool(design.system.is_vector)))
    exe = folder / "driver"
    res = subprocess.run([GCC, *flags, "-I", str(folder), str(folder / f"{name}_dobc.c"),
                          str(folder / "driver.c"), "-o", str(exe), "-lm"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return exe


def _feed(exe: Path, run, dt: float, env=None) -> tuple[np.ndarray, float]:
    """The C's rows (flags, w_hat, xi_hat) on the run's samples and inputs, and dobc_step's u at
    the last sample."""
    lines = [" ".join(f"{v:.17g}" for v in run.x[0])]
    U = np.asarray(run.u).reshape(len(run.t), -1)
    for k in range(1, len(run.t)):
        lines.append(" ".join(f"{v:.17g}" for v in (*run.x[k], *U[k - 1], dt)))
    res = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True,
                         text=True, env=env)
    assert res.returncode == 0, res.stderr
    out = res.stdout.splitlines()
    return np.array([[float(v) for v in line.split()] for line in out[:-1]]), \
        float(out[-1].split()[1])


def _xi(design, run) -> np.ndarray:
    """ξ̂_k = z_k + K φ(x_k) of the Python run (φ = x2 for Duffing: K x2)."""
    K = np.array(design.exosystem.K.evalf(17), dtype=float).ravel()
    return run.z + np.outer(run.x[:, 1], K)


@pytest.mark.parametrize("method", ["lowpass", "euler", "rk4"])
def test_c_agrees_with_the_python_sampled_update(harmonic, method, tmp_path):
    dt = 0.05
    run = dobc_sym.simulate_sampled(harmonic, dt, method, t_final=2.0)
    rows, u_last = _feed(_build(harmonic, method, tmp_path), run, dt)
    w_py, xi_py = np.ravel(run.w_hat)[1:], _xi(harmonic, run)[1:]
    assert np.all(np.abs(rows[:, 1] - w_py) <= 1e-12 * (1 + np.abs(w_py)))
    assert np.all(np.abs(rows[:, 2:] - xi_py) <= 1e-12 * (1 + np.abs(xi_py)))
    # dt = 0.05 is below the euler limit 0.19 and rk4's 0.556: no WSTEP; the states stay in
    # the domain: every flag 0
    assert not rows[:, 0].any()
    # dobc_step at the last sample: the update with the last input, then the law at the new
    # estimate, which the Python run applied there
    assert u_last == pytest.approx(float(np.ravel(run.u)[-1]), rel=1e-12, abs=1e-12)


def test_c_agrees_with_the_continuous_observer_to_first_order(harmonic, tmp_path):
    # the C's w − ŵ at t = 1 against 20 e^{-5} (by hand), at dt = 0.01 and 0.005
    exe = _build(harmonic, "lowpass", tmp_path)
    gaps = []
    for dt in (0.01, 0.005):
        run = dobc_sym.simulate_sampled(harmonic, dt, "lowpass", t_final=1.0)
        rows, _ = _feed(exe, run, dt)
        gaps.append(abs(10 * math.sin(2.0) - rows[-1, 1] - 20 * math.exp(-5)))
    assert 1.8 < gaps[0] / gaps[1] < 2.5


def test_c_flags_euler_past_its_limit_and_lowpass_never(harmonic, tmp_path):
    # dt = 0.5, 2.5 times the certified euler limit (0.19 s): euler's every update has the
    # WSTEP bit (2); the low-pass has none and stays bounded by the amplitude 10
    run = dobc_sym.simulate_sampled(harmonic, 0.5, "lowpass", t_final=20.0)
    low, _ = _feed(_build(harmonic, "lowpass", tmp_path / "lp"), run, 0.5)
    assert not (low[:, 0].astype(int) & 2).any() and np.max(np.abs(low[:, 1])) < 10
    # |G|_1 > 1/2 at this dt: the C's scaling and squaring, equal to scipy's expm to rounding
    w_py = np.ravel(run.w_hat)[1:]
    assert np.all(np.abs(low[:, 1] - w_py) <= 1e-12 * (1 + np.abs(w_py)))
    eul, _ = _feed(_build(harmonic, "euler", tmp_path / "eu"), run, 0.5)
    assert np.all(eul[:, 0].astype(int) & 2)
    header = (tmp_path / "eu" / "duffing_harmonic_dobc.h").read_text()
    limit = float(re.search(r"int flags = dt >= ([0-9.e-]+) \?",
                            (tmp_path / "eu" / "duffing_harmonic_dobc.c").read_text()).group(1))
    assert 0.15 < limit < 0.2 and "certified stability limit of euler" in header


def test_the_ramp_c_runs_under_the_sanitizers(ramp, tmp_path):
    # duffing_ramp (order 2, K = [10, 25]) with w = 4t: the C on the Python samples, built
    # under ASan and UBSan, equal to the Python update as above
    run = dobc_sym.simulate_sampled(ramp, 0.02, "lowpass", t_final=1.0, disturbance="4*t")
    rows, _ = _feed(_build(ramp, "lowpass", tmp_path, flags=(*STRICT, *SANITIZE)), run, 0.02,
                    env=sanitizer_env())
    w_py = np.ravel(run.w_hat)[1:]
    assert np.all(np.abs(rows[:, 1] - w_py) <= 1e-12 * (1 + np.abs(w_py)))


def test_vector_model_c_agrees_with_the_python_sampled_update(tmp_path):
    # arm2_computed_torque (arm2_torques with a controller) with d1 harmonic at 2 rad/s, as
    # tests/test_exosystem_design.py does for arm2_torques: S = 3, q = 2;
    # D(x) depends on q2, so euler is certified for no dt (WSTEP on every update)
    text = (EXAMPLES / "arm2_computed_torque.toml").read_text().replace(
        "P0 = [[20.0, 0.0], [0.0, 20.0]]", "bandwidth = 5.0")
    text = re.sub(r"q2 = \[[^\]]*\]", "q2 = [-0.5, 0.5]", text)
    text += '\n[disturbance_model.d1]\nkind = "harmonic"\nfrequencies = [2.0]\nconstant = false\n'
    d = dobc_sym.derive(model_from_dict(tomllib.loads(text), source="v", default_name="v"))
    for method in ("lowpass", "euler"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")     # euler: certified for no dt (above)
            run = dobc_sym.simulate_sampled(d, 0.01, method, t_final=0.3)
        rows, _ = _feed(_build(d, method, tmp_path / method), run, 0.01)
        w_py = np.asarray(run.w_hat)[1:]
        assert np.all(np.abs(rows[:, 1:3] - w_py) <= 1e-12 * (1 + np.abs(w_py)))
        assert bool(np.all(rows[:, 0].astype(int) & 2)) == (method == "euler")



def test_the_c_own_names_stay_off_the_model(tmp_path):
    # duffing_harmonic with its states named like the exosystem C's locals (xi, gen) and a
    # parameter named xi_new: the C compiles clean and equals the Python update as above
    text = (EXAMPLES / "duffing_harmonic.toml").read_text()
    text = re.sub(r"\bx1\b", "xi", re.sub(r"\bx2\b", "gen", re.sub(r"\bk0\b", "xi_new", text)))
    d = dobc_sym.derive(model_from_dict(tomllib.loads(text), source="n", default_name="n"))
    run = dobc_sym.simulate_sampled(d, 0.05, "lowpass", t_final=1.0)
    rows, _ = _feed(_build(d, "lowpass", tmp_path), run, 0.05)
    w_py = np.ravel(run.w_hat)[1:]
    assert np.all(np.abs(rows[:, 1] - w_py) <= 1e-12 * (1 + np.abs(w_py)))


ERRORS = textwrap.dedent("""
    #include <math.h>
    #include <stdio.h>
    #include <string.h>
    #include "duffing_harmonic_dobc.h"
    int main(void)
    {
        duffing_harmonic_params p;
        duffing_harmonic_state s, kept;
        double x[2] = {0.1, 0.2}, bad[2] = {NAN, 0.0}, huge[2] = {0.0, 1e308};
        double w = 7.0, xi[2] = {7.0, 7.0};
        duffing_harmonic_params_default(&p);
        duffing_harmonic_init(&s, x, &p);
        kept = s;
        int e1 = duffing_harmonic_observer_update(&s, x, 0.0, -1.0, &p, &w, xi);
        int e2 = duffing_harmonic_observer_update(&s, bad, 0.0, 0.01, &p, &w, xi);
        int e3 = duffing_harmonic_observer_update(&s, huge, 0.0, 0.01, &p, &w, xi);
        /* a finite dt whose (A - K n C) dt overflows: |G|_1 infinite in e^G */
        int e4 = duffing_harmonic_observer_update(&s, x, 0.0, 1e308, &p, &w, xi);
        int same = memcmp(&s, &kept, sizeof s) == 0 && w == 7.0 && xi[0] == 7.0;
        int ok = duffing_harmonic_observer_update(&s, x, 0.0, 0.0, &p, &w, xi);
        printf("%d %d %d %d %d %d %.17g\\n", e1, e2, e3, e4, same, ok, w);
        return 0;
    }
""")


@pytest.mark.parametrize("method", ["lowpass", "euler", "rk4"])
def test_c_errors_change_nothing(harmonic, method, tmp_path):
    # EDT (-1) for dt < 0, EINPUT (-2) for a NaN in x, ERANGE (-3) where K phi(x) overflows
    # (x2 = 1e308: 10 x2 is infinite) and where dt = 1e308 overflows -10 n dt: the state and the outputs untouched; then dt = 0 at the first sample
    # leaves xi_hat = 0 (z unchanged, x the same): w_hat = 0, flags 0
    folder = tmp_path
    _build(harmonic, method, folder)                 # writes the files (and its own driver)
    (folder / "errors.c").write_text(ERRORS)
    exe = folder / "errors"
    res = subprocess.run([GCC, *STRICT, *SANITIZE, "-I", str(folder),
                          str(folder / "duffing_harmonic_dobc.c"), str(folder / "errors.c"),
                          "-o", str(exe), "-lm"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True, env=sanitizer_env())
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["-1", "-2", "-3", "-3", "1", "0", "0"]


NO_PARAMETERS = """
name = "nop"
states = ["x1"]
[dynamics]
f  = ["-x1"]
g1 = ["1"]
g2 = ["1"]
h  = "x1"
[disturbance_model]
kind = "polynomial"
order = 2
[observer]
bandwidth = 3.0
"""


def test_a_model_without_parameters_generates_strict_c(tmp_path):
    """Audit finding 4: an exosystem model with no [parameters] (its gain exact, so NAME_params
    had no field at all) stopped with "ValueError: max() arg is an empty sequence".  By hand:
    A = [[0, 1], [0, 0]], C = [1, 0], n = 1, poles −3, −3: s² + k1 s + k2 = (s + 3)², K = [6, 9];
    x1' = −x1 + 2 from 0 gives x1 = 2 (1 − e^{−t}) and the estimate of w = 2 converges to 2."""
    from dobc_sym.cli import main
    model = tmp_path / "nop.toml"
    model.write_text(NO_PARAMETERS)
    out = tmp_path / "D"
    assert main(["generate", str(model), "--target", "c", "--out", str(out)]) == 0
    assert "unused" in (out / "nop_dobc.h").read_text()
    assert list(dobc_sym.derive(dobc_sym.load_model(model)).exosystem.K) == [6, 9]
    (out / "driver.c").write_text(textwrap.dedent("""
        #include <stdio.h>
        #include "nop_dobc.h"
        int main(void)
        {
            nop_params p;
            nop_state s;
            double x[1] = {0.0}, w = 0.0, xi[2];
            int flags = 0;
            nop_params_default(&p);
            nop_init(&s, x, &p);
            for (int k = 1; k <= 500; ++k) {
                x[0] = 2.0 * (1.0 - exp(-0.01 * k));
                flags |= nop_observer_update(&s, x, 0.0, 0.01, &p, &w, xi);
            }
            printf("%d %.17g\\n", flags, w);
            return 0;
        }
    """).replace("#include <stdio.h>", "#include <math.h>\n#include <stdio.h>"))
    exe = tmp_path / "driver"
    res = subprocess.run([GCC, *STRICT, "-pedantic", "-I", str(out), str(out / "nop_dobc.c"),
                          str(out / "driver.c"), "-o", str(exe), "-lm"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    flags, w = subprocess.run([str(exe)], capture_output=True, text=True,
                              check=True).stdout.split()
    assert flags == "0" and abs(float(w) - 2.0) < 1e-3
