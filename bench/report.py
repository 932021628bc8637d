"""`dobc-sym report examples/duffing.toml -o r.html` (with the figure) against `dobc-sym derive`
of the same model, both as fresh processes measured in the same run (wall time, best of 3).
Target: the report with its figure under 3 s.  Also the chain benchmark's chain_system(10)
report (the expressions in full are ~23 million operations; the page shows them over common
subexpressions) in-process: its time and size."""
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path[:0] = [ROOT, HERE, os.path.join(ROOT, "tests")]  # tests/support/chain.py

import dobc_sym  # noqa: E402
from support.chain import chain_system  # noqa: E402

DUFFING = os.path.join(ROOT, "examples", "duffing.toml")


def wall(args, runs=3):
    env = dict(os.environ, PYTHONPATH=ROOT)
    best = float("inf")
    for _ in range(runs):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "dobc_sym", *args], check=True, env=env,
                       stdout=subprocess.DEVNULL)
        best = min(best, time.perf_counter() - t)
    return best


def main():
    with tempfile.TemporaryDirectory() as tmp:
        derive = wall(["derive", DUFFING])
        figures = {}
        for name in ("r.html", "r.md", "r.tex"):
            figures[name] = wall(["report", DUFFING, "-o", os.path.join(tmp, name)])
        bare = wall(["report", DUFFING, "-o", os.path.join(tmp, "n.html"), "--no-simulation"])
        size = os.path.getsize(os.path.join(tmp, "r.html"))
    print(f"dobc-sym derive duffing (baseline)        {derive:6.2f} s")
    for name, t in figures.items():
        print(f"dobc-sym report duffing -o {name:<7} figure {t:6.2f} s   (target < 3 s)")
    print(f"dobc-sym report duffing --no-simulation   {bare:6.2f} s   (html {size} bytes with figure)")
    design = dobc_sym.derive(chain_system(10))
    t = time.perf_counter()
    page = dobc_sym.report(design, "html")
    print(f"report chain_system(10) html (in-process) {time.perf_counter() - t:6.2f} s   "
          f"{len(page) / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
