"""The return-flag tests of the generated step, in fewer operations (#25 item 3).

Before, the sampled functions tested every caller's value for a NaN or an infinity before any
work (NAME_EINPUT) and every new value before the stores (NAME_ERANGE): about a fifth of the
Duffing Euler step.  Now the ERANGE test is of the new values that no other new value reaches
through + - * (a NaN or an infinity in a value reached so makes the value reaching it one: the
same test), an input that only sums, differences and products read is tested where that test
fails (it cannot pass then), and a state the [domain] box bounds is tested with the box, first
(inside the box it is finite).  The return values are those of before in every case: the
existing tests (tests/test_c_nonfinite.py, tests/test_c.py, tests/test_c_hardening.py) check
them for every example and discretization; these tests check which values each test reads.
"""
from __future__ import annotations

import re

from conftest import EXAMPLES

import dobc_sym
from dobc_sym.backends import c as cgen
from dobc_sym.codegen.cprint import Output, emit
from dobc_sym.codegen.ir import Dag


def _held_block():
    """a = x + y, b = 2 a, c = exp(a), d = 1/y, e = sin(x), each stored (held)."""
    dag = Dag()
    x, y = dag.leaf("x[0]", "x1", 0), dag.leaf("x[1]", "x2", 1)
    a = dag.add(x, y)
    b = dag.scale(a, 2.0)
    c = dag.call("exp", [a])
    d = dag.mul([(y, -1)])
    e = dag.call("sin", [x])
    outs = [Output(f"s->v[{i}] = {{}};", n) for i, n in enumerate((a, b, c, d, e))]
    return emit(dag, outs, [], set(), hold=True)


def test_the_finite_test_reads_the_values_no_other_reaches():
    blk = _held_block()
    text = dict(re.findall(r"s->v\[(\d)\] = (\w+);", "\n".join(blk.lines)))
    a, b, c, d, e = (text[str(i)] for i in range(5))
    assert blk.held == [a, b, c, d, e]
    # by hand: b = 2 a, so a NaN or an infinity in a makes b one (2*inf = inf, 2*NaN = NaN):
    # a is not tested; exp(-inf) = 0 and 1/inf = 0, so c does not test a and d does not test
    # y; e = sin(x) is reached by no other value
    assert blk.finite == [b, c, d, e]


def test_the_inputs_a_finite_test_carries():
    blk = _held_block()
    # b = 2 (x + y) is finite only where x and y are (+ and * keep a NaN or an infinity)
    assert blk.covers == {"x[0]", "x[1]"}
    # x reaches exp (through a) and sin, y exp and a denominator: neither is tested late (a libm
    # call on inf may set errno; 1/y of an infinite y is 0, a division by 0 after)
    assert blk.weak == {"x[0]", "x[1]"}


def _function(c_text: str, fn: str) -> str:
    return c_text.split(f"int {fn}(")[1].split("\n}\n")[0]


def test_duffing_tests_its_inputs_where_it_tests_the_new_values():
    design = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))
    c = cgen.generate_files(design, "euler")["duffing_dobc.c"]
    step = _function(c, "duffing_dobc_step")
    # x1 and x2 enter f3 x1^3 + f1 x1 + c x2 and r[0] = yd enters k1 (yd - x1): products and
    # sums only, and all reach u_new = -(t5 + t4 w_est): no test before the work
    before, after = step.split("const double x1 = x[0];")
    assert "isfinite" not in before
    assert ("if (!isfinite(t6) || !isfinite(t7) || !isfinite(lam) || !isfinite(u_new)) {"
            in after)
    assert "if (!isfinite(x[0]) || !isfinite(x[1]) || !isfinite(r[0])) {" in after
    # the box test stays after the stores, one comparison a state: [-0.5, 0.5] and [-5, 5]
    assert "if (!(fabs(x1) <= 0.5) || !(fabs(x2) <= 5.0)) {" in after


def test_the_arm_tests_the_angles_with_the_box_first():
    design = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "arm2_torques.toml"))
    for disc in cgen.DISCRETIZATIONS:
        c = cgen.generate_files(design, disc)["arm2_torques_dobc.c"]
        upd = _function(c, "arm2_torques_observer_update")
        before, after = upd.split("const double q1 = x[0];")
        # q1 and q2 go through cos and sin: tested before any call, but only outside the box
        # (|q1|, |q2| <= 3.2 and |q1d|, |q2d| <= 5 are finite)
        box = before.index("if (!(fabs(x[0]) <= 3.2) || !(fabs(x[1]) <= 3.2) || "
                           "!(fabs(x[2]) <= 5.0) ||")
        einput = before.index("if (!isfinite((x[0] - x[0]) + (x[1] - x[1]))) {")
        assert box < einput < before.index("flags = arm2_torques_WDOMAIN;")
        # the rates and u_prev enter by + - * only: tested where the new values fail
        assert ("if (!isfinite(((x[2] - x[2]) + (x[3] - x[3])) + ((u_prev[0] - u_prev[0]) +"
                in after)
        assert "fabs(q1)" not in after and "WDOMAIN" not in after      # the box is tested once


def _held_pair(second_calls: bool):
    """s->v[0] = x + y and s->v[1] = x*y (or exp(x*y)), then s->v[2] = (x + y)*(x*y): held."""
    dag = Dag()
    x, y = dag.leaf("x[0]", "x1", 0), dag.leaf("x[1]", "x2", 1)
    a, b = dag.add(x, y), dag.times(x, y)
    second = dag.call("exp", [b]) if second_calls else b
    outs = [Output(f"s->v[{i}] = {{}};", n)
            for i, n in enumerate((a, second, dag.times(a, second)))]
    return emit(dag, outs, [], set(), hold=True)


def test_the_first_entry_is_tested_before_the_second_is_computed():
    from dobc_sym.backends.c.flags import _early_point
    blk = _held_pair(second_calls=False)
    first = blk.held[0]
    at = _early_point(blk)
    # by hand: the first held value x + y is computed on the line before index ``at``, the
    # second, x*y, after it; the test where the stores begin keeps (x + y)*(x*y), which both
    # reach through *
    assert blk.lines[at - 1].strip().startswith(f"const double {first} = ")
    assert any(line.strip().startswith(f"const double {blk.held[1]} = ")
               for line in blk.lines[at:blk.stores])
    # with exp(x*y) after the split, an early return would skip a call that may set errno
    assert _early_point(_held_pair(second_calls=True)) is None


def _stored(fn: str, target: str) -> str:
    return re.search(rf"{re.escape(target)} = (\w+);", fn).group(1)


def test_the_vector_steps_test_their_first_entry_in_a_block_of_its_own():
    """The entries of a vector update are the same operations on other data, which gcc's
    straight-line vectorizer packs into 2-wide registers, slower here (bench/vector_c.py); it
    packs one basic block only: the first entry's test puts entry 0 and entry 1 in two."""
    for example, fns in (("arm2_torques", ["observer_update"]),
                         ("arm2_computed_torque", ["observer_update", "dobc_step"])):
        design = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / f"{example}.toml"))
        for disc in cgen.DISCRETIZATIONS:
            c = cgen.generate_files(design, disc)[f"{example}_dobc.c"]
            for fn in fns:
                body = _function(c, f"{example}_{fn}")
                array = "s->w_hat" if disc == "lowpass" else "s->z"
                v0, v1 = _stored(body, f"{array}[0]"), _stored(body, f"{array}[1]")
                test = body.index(f"if (isnan({v0} - {v0})) {{\n        goto nonfinite;")
                assert body.index(f"const double {v0} = ") < test
                assert test < body.index(f"const double {v1} = ")
                # the jump lands in the body of the test where the stores begin, once
                final = body.index("nonfinite:;")
                assert test < final < body.index(f"{array}[0] = {v0};")
                assert body.count("nonfinite") == 2
                if disc == "lowpass" and fn == "observer_update":
                    # w_hat[0] is one of the values that test reads: tested once, first
                    assert f"if (!isfinite({v1})) {{\n        nonfinite:;" in body


def test_a_test_of_many_values_over_several_lines_takes_the_jump_in_its_body(tmp_path):
    # 10 inputs and 10 disturbances: the test where the stores begin reads more values than
    # one line holds (its condition wraps); the split's label still opens its body (this was
    # an internal error, exit 1: an assertion that the body opens within 4 lines of the test,
    # found in review)
    from support.compilers import CC, STRICT, run
    from support.diagonal import diagonal_system
    design = dobc_sym.derive(diagonal_system(10))
    for disc in ("euler", "rk4"):
        c = cgen.generate_files(design, disc)["diag10_dobc.c"]
        body = _function(c, "diag10_observer_update")
        test = body.index("if (isnan(")
        final = body.index("nonfinite:;")
        opened = body.rindex("{\n", 0, final)
        assert test < opened < final and body.count("nonfinite") == 2
        src = tmp_path / f"{disc}.c"
        src.write_text(c, encoding="utf-8")
        (tmp_path / "diag10_dobc.h").write_text(
            cgen.generate_files(design, disc)["diag10_dobc.h"], encoding="utf-8")
        run([CC, *STRICT, "-c", str(src), "-o", str(tmp_path / f"{disc}.o")])
