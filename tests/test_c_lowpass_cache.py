"""The lowpass step keeps its pole (issue #12 item 18) and gives the same numbers to the last bit.

While -p0·n̄·dt is the same as at the previous sample (a constant n and a fixed period) the
step takes a = exp(-q) and expm1(-q)/(-q) from the state instead of calling expm1.  The
numbers must not change: the generated code of every example is run side by side with the
code generated before the cache (tests/data/lowpass_before/, the golden lowpass files of the
commit before it) over the same samples — runs of a fixed dt and x (cache hits), a dt that
changes every sample, dt = 0, the smallest subnormal dt, steps far past 1/(p0 n) — and every
return value, u and w_hat is compared as the bits printed by %a.
"""
from __future__ import annotations

import math
import re
import shutil
import zlib
from pathlib import Path

import numpy as np
import pytest

from conftest import EXAMPLES, ROOT, scalar_examples
from support.compilers import GCC, STRICT, needs_gcc, run
from test_c_hardening import box

import dobc_sym
from dobc_sym.backends import c as cgen

BEFORE = ROOT / "tests" / "data" / "lowpass_before"
MODELS = scalar_examples()       # the scalar low-pass (the vector one: tests/test_c.py)

DRIVER = """
#include <stdio.h>
#include "{name}_dobc.h"
int main(void)
{{
    {name}_params p;
    {name}_state s, o;
    double x0[{name}_NX], x[{name}_NX], r[{name}_NR + 1], dt, u = 0.0, w = 0.0, wo = 0.0;
    int i, rc, ro;
    {name}_params_default(&p);
    for (i = 0; i < {name}_NX; ++i) if (scanf("%lf", &x0[i]) != 1) return 2;
    {name}_init(&s, x0, &p);
    {name}_init(&o, x0, &p);
    for (;;) {{
        for (i = 0; i < {name}_NX; ++i) if (scanf("%lf", &x[i]) != 1) return 0;
        for (i = 0; i < {name}_NR; ++i) if (scanf("%lf", &r[i]) != 1) return 2;
        if (scanf("%lf", &dt) != 1) return 2;
{step}
        ro = {name}_observer_update(&o, x, 0.25, dt, &p, &wo);
        printf("%d %a %a %d %a\\n", rc, u, w, ro, wo);
    }}
}}
"""
STEP = "        rc = {name}_dobc_step(&s, x, r, dt, &p, &u, &w);"
NO_STEP = "        rc = 0; (void)s;"


def samples(design, seed: str) -> list[str]:
    rng = np.random.default_rng(zlib.crc32(seed.encode()))
    lo, hi = np.array(box(design)).T
    nr = len(design.system.references) if design.control is not None else 0
    rate = abs(float(design.p0)) * float(design.n_max)
    rows = []

    def add(x, dt):
        r = rng.uniform(-0.5, 0.5, nr) * 0.01
        rows.append(" ".join(repr(float(v)) for v in (*x, *r, dt)))

    x = lo + (hi - lo) * rng.random(len(lo))
    for dt in (0.0, 1e-3 / rate, 1e-3 / rate, 5e-324, 0.5 / rate):
        for _ in range(20):                     # fixed x and dt: the cache's case
            add(x, dt)
        for _ in range(20):                     # fixed dt, moving x (n may change)
            add(lo + (hi - lo) * rng.random(len(lo)), dt)
    for _ in range(200):                        # dt and x change every sample
        add(lo + (hi - lo) * rng.random(len(lo)), 10.0 ** rng.uniform(-9, math.log10(30)) / rate)
    return [" ".join(repr(float(v)) for v in lo + (hi - lo) * 0.5), *rows]


def build(folder: Path, name: str, has_ctrl: bool) -> Path:
    step = (STEP if has_ctrl else NO_STEP).format(name=name)
    (folder / "drv.c").write_text(DRIVER.format(name=name, step=step))
    exe = folder / "drv"
    res = run([GCC, *STRICT, "-O2", "-I", folder, folder / f"{name}_dobc.c", folder / "drv.c",
               "-o", exe, "-lm"])
    assert res.returncode == 0, res.stderr
    return exe


@needs_gcc
@pytest.mark.parametrize("path", MODELS, ids=lambda p: p.stem)
def test_cached_pole_gives_the_same_bits(path, tmp_path):
    design = dobc_sym.derive(dobc_sym.load_model(path))
    name, has_ctrl = design.system.name, design.control is not None
    new, old = tmp_path / "new", tmp_path / "old"
    new.mkdir()
    old.mkdir()
    for fname, text in cgen.generate_files(design).items():
        (new / fname).write_text(text)
    for suffix in (".c", ".h"):
        shutil.copy(BEFORE / f"{name}_dobc{suffix}", old / f"{name}_dobc{suffix}")
    assert "s->neg_q" in (new / f"{name}_dobc.c").read_text()
    assert "s->neg_q" not in (old / f"{name}_dobc.c").read_text()
    text = "\n".join(samples(design, name)) + "\n"
    outs = [run([build(folder, name, has_ctrl)], input=text) for folder in (new, old)]
    assert all(o.returncode == 0 for o in outs), [o.stderr for o in outs]
    got, want = (o.stdout.splitlines() for o in outs)
    assert len(got) == len(want) == len(text.splitlines()) - 1
    for k, (a, b) in enumerate(zip(got, want)):
        assert a == b, (k, a, b)


def test_the_cache_is_hit_and_missed_as_documented():
    """Duffing: one expm1 per step in the text, inside the block that runs on a new -q only."""
    design = dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))
    c = cgen.generate_files(design)["duffing_dobc.c"]
    step = c.split("int duffing_dobc_step(")[1].split("\n}\n")[0]
    code = re.sub(r"/\*.*?\*/", "", step, flags=re.S)
    assert code.count("expm1(") == 1 and code.count(" exp(") == 1
    block = step.split("if (neg_q != s->neg_q) {")[1].split("    }\n")[0]
    assert "expm1(neg_q)" in block and "exp(neg_q)" in block
    assert "s->neg_q = neg_q;" in step and "s->decay = decay;" in step
    init = c.split("void duffing_init(")[1].split("\n}\n")[0]
    assert "s->neg_q = 0.0;" in init and "s->decay = 1.0;" in init and "s->ratio = 1.0;" in init
