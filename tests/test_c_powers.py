"""Integer powers in the C target (issue 20, item 7): nested powers fold to x^k with k up to
1000^100; the C lowering multiplies out k <= 64 and calls pow above, with the sign of an odd k
kept where the double nearest k is even (k > 2^53).  Before, x^(10^297) recursed ~2000 deep in
the binary expansion and raised RecursionError."""
from __future__ import annotations

import textwrap

import pytest

import dobc_sym
from dobc_sym.backends import c as cgen

from test_c import build, needs_gcc, run, write

MODEL = """
name = "pw"
states = ["x1", "x2"]
[dynamics]
f = ["x2", "-x1"]
g1 = ["0", "1"]
g2 = ["0", "1"]
h = "x1"
[observer]
p0 = 4.0
[controller]
alpha = "{alpha}"
"""

DRIVER = textwrap.dedent("""
    #include <stdio.h>
    #include <stdlib.h>
    #include "pw_dobc.h"
    int main(int argc, char **argv)
    {
        pw_params p;
        pw_state s;
        double x[2] = {0.0, 0.0};
        double u, w;
        (void)argc;
        x[0] = strtod(argv[1], NULL);
        pw_params_default(&p);
        pw_init(&s, x, &p);
        if (pw_dobc_step(&s, x, NULL, 0.0, &p, &u, &w) != 0) return 1;
        printf("%.17g %.17g\\n", u, w);
        return 0;
    }
    """)


def nested(depth: int) -> str:
    """x1 raised to 999, depth times: x1^(999^depth), an odd exponent."""
    return "(" * depth + "x1" + "**999)" * depth


def test_a_power_of_ten_to_the_297_generates(write_model):
    # 99 nested **1000 (the reproducer pownest100.toml has the same form): x1^(10^297)
    text = MODEL.format(alpha="(" * 99 + "x1" + "**1000)" * 99)
    design = dobc_sym.derive(dobc_sym.load_model(write_model(text)))
    c = cgen.generate_files(design)["pw_dobc.c"]
    assert "pow(x1, 1e+297)" in c


@needs_gcc
@pytest.mark.parametrize("depth, x1, u", [
    (1, "-1.0", 1.0),      # -(-1)^999 = 1 (999 > 64: x·pow(x, 998))
    (6, "-1.0", 1.0),      # 999^6 ≈ 9.94e17 > 2^53 is odd: -(-1)^k = 1 (pow alone gives -1)
    (6, "1.0", -1.0),
    (6, "0.5", -0.0),      # 0.5^k underflows to 0
    (2, "-1.0", 1.0),      # 999^2 = 998001, odd
])
def test_large_odd_powers_keep_their_sign(write_model, tmp_path, depth, x1, u):
    design = dobc_sym.derive(dobc_sym.load_model(write_model(
        MODEL.format(alpha="-" + nested(depth)))))
    folder = write(cgen.generate_files(design), tmp_path / "gen")
    out = run(build(folder, "pw", DRIVER), x1)[0]
    assert out[1] == 0.0 and out[0] == u       # w_hat = 0 at the first sample: u = alpha


def test_a_power_beyond_the_range_of_a_double_is_a_translation_error():
    # (x^(10^200))^(10^200) folds to x^(10^400) in the DAG; 10^400 > 1.8e308, the largest
    # double, so no C pow call can hold it; the lowering said so with an error class it had not
    # imported (a NameError, an internal error)
    from dobc_sym.codegen.cprint import Output, emit
    from dobc_sym.codegen.ir import Dag
    from dobc_sym.errors import TranslationError

    dag = Dag()
    node = dag.mul([(dag.mul([(dag.leaf("x[0]"), 10 ** 200)]), 10 ** 200)])
    with pytest.raises(TranslationError, match="k of 401 digits, beyond the range of a double"):
        emit(dag, [Output("*y = {};", node)], [], set())
