"""A NaN or an overflow never enters the generated observer's state (issue #12 item 11).

Before: after one NaN or inf in x (or a NaN reference) every later good step returned 0 with a
NaN u and w_hat, and without a [domain] even the bad step returned 0; lowpass at dt = 1.8e307
and rk4 at dt = 1e300 stored NaN.  Now a non-finite x, r or u_prev is ``NAME_EINPUT`` before any
work, a new value that is not finite ``NAME_ERANGE`` before any store; either way the state and
the outputs are as they were, so the next good sample gives, to the last bit, what it gives
when the bad call never happened.

For every example and discretization, with gcc and clang under the strict flags, and for
Duffing under -fsanitize=address,undefined,float-divide-by-zero and under valgrind.
"""
from __future__ import annotations


import numpy as np
import pytest

from conftest import scalar_examples

from support.compilers import SANITIZE, run, sanitizer_env
from test_c_hardening import VALGRIND, prepared, random_points
from dobc_sym.backends import c as cgen

EINPUT, ERANGE = cgen.RETURN_CODES["EINPUT"], cgen.RETURN_CODES["ERANGE"]
MODELS = scalar_examples()       # the scalar C API (the vector C: tests/test_c.py)

DRIVER = """
#include <math.h>
#include <stdio.h>
#include <string.h>
#include "{name}_dobc.h"

static const double x0[{name}_NX] = {{{x0}}};
static const double x1[{name}_NX] = {{{x1}}};
static const double x2[{name}_NX] = {{{x2}}};
static const double r[{name}_NR + 1] = {{{r}}};

/* one call: dobc_step with a controller, else observer_update under u_prev = 0.5 */
static int call(int step, {name}_state *s, const double *x, const double *rr, double u_prev,
                double dt, const {name}_params *p, double *u, double *w)
{{
{call}
}}

static int finite_state(const {name}_state *s)
{{
    const double *d = (const double *)(const void *)s;
    size_t i;
    for (i = 0; i < sizeof *s/sizeof(double); ++i) if (!isfinite(d[i])) return 0;
    return 1;
}}

/* each bad call: its code, and neither the state nor the outputs changed; then the good step
   that follows gives the reference run's numbers to the last bit.  Prints one code per call. */
int main(void)
{{
    const double inf = HUGE_VAL;
    const double not_a_number = inf - inf;
    {name}_params p;
    {name}_state s, ref, copy;
    double xb[{name}_NX], rb[{name}_NR + 1], u = 0.0, w = 0.0, ur = 0.0, wr = 0.0;
    int i, k, rc, rr, step;
    {name}_params_default(&p);
    for (step = 0; step <= {has_ctrl}; ++step) {{
        {name}_init(&s, x0, &p);
        {name}_init(&ref, x0, &p);
        if (call(step, &s, x1, r, 0.5, {dt}, &p, &u, &w) < 0) return 2;
        if (call(step, &ref, x1, r, 0.5, {dt}, &p, &ur, &wr) < 0) return 2;
        for (k = 0; k < 3*{name}_NX + {name}_NR + 3; ++k) {{
            double dt = {dt}, u_prev = 0.5;
            memcpy(xb, x2, sizeof xb);
            memcpy(rb, r, sizeof rb);
            if (k < 3*{name}_NX) xb[k/3] = k % 3 == 0 ? not_a_number : k % 3 == 1 ? inf : -inf;
            else if (k < 3*{name}_NX + {name}_NR) rb[k - 3*{name}_NX] = not_a_number;
            else if (k == 3*{name}_NX + {name}_NR) u_prev = not_a_number;
            else if (k == 3*{name}_NX + {name}_NR + 1) dt = {huge_dt};
            else dt = 1.7976931348623157e308;
            copy = s;
            u = w = 12345.0;
            rc = call(step, &s, xb, rb, u_prev, dt, &p, &u, &w);
            printf("%d ", rc);
            if (rc < 0 && (memcmp(&s, &copy, sizeof s) != 0 || u != 12345.0 || w != 12345.0))
                return 3;
            if (rc >= 0) {{              /* accepted: finite, and the test restarts both runs */
                if (!finite_state(&s) || !isfinite(w) || (step && !isfinite(u))) return 4;
                s = ref;
            }}
        }}
        u = ur = w = wr = 0.0;
        rc = call(step, &s, x2, r, 0.5, {dt}, &p, &u, &w);
        rr = call(step, &ref, x2, r, 0.5, {dt}, &p, &ur, &wr);
        if (rc != rr || memcmp(&s, &ref, sizeof s) != 0 || memcmp(&w, &wr, sizeof w) != 0
            || memcmp(&u, &ur, sizeof u) != 0) return 5;
        for (i = 0; i < 3; ++i) {{    /* a bad first call after init changes nothing either */
            {name}_init(&s, x0, &p);
            copy = s;
            memcpy(xb, x0, sizeof xb);
            xb[0] = i == 0 ? not_a_number : i == 1 ? inf : -inf;
            rc = call(step, &s, xb, r, 0.5, {dt}, &p, &u, &w);
            printf("%d ", rc);
            if (rc != {name}_EINPUT || memcmp(&s, &copy, sizeof s) != 0) return 6;
        }}
        printf("\\n");
    }}
    return 0;
}}
"""
CALL_CTRL = """    if (step) return {name}_dobc_step(s, x, rr, dt, p, u, w);
    (void)u;
    return {name}_observer_update(s, x, u_prev, dt, p, w);"""
CALL_OBS = """    (void)step; (void)rr; (void)u;
    return {name}_observer_update(s, x, u_prev, dt, p, w);"""


#: the first huge dt per discretization: those the issue found storing NaN (lowpass, rk4)
HUGE_DT = {"lowpass": "1.8e307", "euler": "1e300", "rk4": "1e300"}


def driver(m, disc: str) -> str:
    pts = random_points(m.design, 3, "nonfinite" + m.name)
    dt = 0.1 / (abs(float(m.design.p0)) * float(m.design.n_max))
    nums = lambda a: ", ".join(repr(float(v)) for v in np.ravel(a))  # noqa: E731
    call = (CALL_CTRL if m.has_ctrl else CALL_OBS).format(name=m.name)
    return DRIVER.format(name=m.name, x0=nums(pts["x"][0]), x1=nums(pts["x"][1]),
                         x2=nums(pts["x"][2]), r=nums([*pts["r"][0], 0.0]), call=call,
                         has_ctrl=int(m.has_ctrl), dt=repr(dt), huge_dt=HUGE_DT[disc])


def codes(_m, out: str) -> list[list[int]]:
    return [[int(v) for v in line.split()] for line in out.splitlines()]


def expected(m, step: int) -> list:
    """The codes of the bad calls but the two huge dt: EINPUT for every non-finite x (3 per
    state), then per reference EINPUT in dobc_step (observer_update takes no r: a good step),
    then EINPUT for u_prev in observer_update (dobc_step takes none: a good step).  ``None``:
    any code of a good step (0 or warning bits)."""
    return ([EINPUT] * (3 * m.nx) + [EINPUT if step else None] * m.nr
            + [None if step else EINPUT])


def same(codes_: list[int], want: list) -> bool:
    return len(codes_) == len(want) and all(
        c == w if w is not None else c >= 0 for c, w in zip(codes_, want))


@pytest.fixture(scope="module", params=MODELS, ids=lambda p: p.stem)
def model(request, tmp_path_factory):
    return prepared(request.param, tmp_path_factory)


@pytest.mark.parametrize("cc", ["gcc", "clang"])
@pytest.mark.parametrize("disc", cgen.DISCRETIZATIONS)
def test_non_finite_inputs_change_nothing(model, disc, cc):
    exe = model.program("nonfinite", disc, cc, driver(model, disc))
    res = run([exe])
    assert res.returncode == 0, f"exit {res.returncode}: {res.stdout}"
    lines = codes(model, res.stdout)
    assert len(lines) == 1 + model.has_ctrl
    for step, line in enumerate(lines):
        n = 3 * model.nx + model.nr + 1
        assert same(line[:n], expected(model, step)), (step, line)
        # the huge dt: an error or a finite, stored update (the driver checked which)
        assert all(c in (ERANGE, 0, 1, 2, 3) for c in line[n:n + 2]), (step, line)
        assert line[n + 2:] == [EINPUT] * 3, (step, line)


def _duffing_codes(tmp_path_factory, disc, cc="gcc", flags=("-O2",)):
    m = prepared(__import__("conftest").EXAMPLES / "duffing.toml", tmp_path_factory)
    exe = m.program("nonfinite", disc, cc, driver(m, disc), flags=flags)
    return m, exe


@pytest.mark.parametrize("disc, huge", [("lowpass", [ERANGE, ERANGE]),
                                         ("euler", [2, ERANGE]), ("rk4", [ERANGE, ERANGE])])
def test_duffing_huge_dt_is_an_error(tmp_path_factory, disc, huge):
    """Duffing (2 states, 1 reference): x NaN/inf/-inf per state, r NaN, u_prev NaN are
    EINPUT.  lowpass at dt = 1.8e307 (dt·D overflows) and rk4 at dt = 1e300 (the stages
    overflow) are ERANGE: before, both stored NaN (rk4 returned WSTEP).  euler at dt = 1e300
    stays finite (rate_z = 0 for the matched Duffing: z + dt·rate_0) and is stored with WSTEP;
    at dt = DBL_MAX every update overflows."""
    m, exe = _duffing_codes(tmp_path_factory, disc)
    res = run([exe])
    assert res.returncode == 0, res.stdout
    lines = codes(m, res.stdout)
    assert lines[0] == [EINPUT] * 6 + [0, EINPUT, *huge] + [EINPUT] * 3  # observer_update
    assert lines[1] == [EINPUT] * 7 + [0, *huge] + [EINPUT] * 3        # dobc_step


@pytest.mark.parametrize("disc", cgen.DISCRETIZATIONS)
def test_duffing_non_finite_under_sanitizers(tmp_path_factory, disc):
    m, exe = _duffing_codes(tmp_path_factory, disc, flags=SANITIZE)
    env = sanitizer_env()
    res = run([exe], env=env)
    assert res.returncode == 0 and "runtime error" not in res.stderr, res.stderr


@pytest.mark.parametrize("disc", cgen.DISCRETIZATIONS)
def test_duffing_non_finite_under_valgrind(tmp_path_factory, disc):
    if VALGRIND is None:
        pytest.skip("valgrind is not on PATH (apt-get install -y valgrind)")
    m, exe = _duffing_codes(tmp_path_factory, disc, flags=("-O2", "-g"))
    res = run([VALGRIND, "--error-exitcode=1", "-q", exe])
    assert res.returncode == 0 and res.stderr.strip() == "", res.stderr
