"""`derive` at CasADi's pace (#25 item 2): the chain benchmark (ρ = n) at n = 12, 16, 20.

For each n, in one run:

* in process: ``dobc_sym.derive`` (every certificate included) in a fresh process, imports done
  first and not counted, against a CasADi SX peer computing the same quantities — L_f^(ρ−1)h by
  ``jtimes`` (``casadi.cse`` after each step: without it the SX graph explodes, 44 s at n = 16),
  n = L_g2 L_f^(ρ−1)h, p = p0·φ, l = ∇p (``gradient``),
  ż = −p0 n (z + p) − p0 L_(f+g1 u) φ, ŵ = z + p, all through one final ``casadi.cse`` (target: within 1.5×);
* the text of the design (``Derivation.to_text``, what ``dobc-sym derive`` prints) in the same
  process, and its size;
* the command ``dobc-sym derive chainN.toml`` (wall, interpreter start, certification and
  printing included) against the in-process derive + text (target: within 2×).

Each figure is the best of ``--rounds`` (default 3) fresh processes, the in-process run and the
command interleaved so that the machine's load falls on both alike (the median ratio is printed
too); every process runs with bytecode caches, as an installed package does (bench/cold_start.py).
The last column is the same ratio in CPU time (the command's process against the in-process
derive + text), which other work on a shared machine inflates far less than the wall clock.

Run: python bench/derive_speed.py [--rounds K] [n ...]
"""
from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]   # tests/support/chain.py

#: as a user runs it: with bytecode caches (the warm-up run writes them here), whatever this
#: shell's PYTHONDONTWRITEBYTECODE says
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def casadi_peer(n: int) -> float:
    """Seconds for the design's quantities in CasADi SX with ``casadi.cse``."""
    import casadi as ca
    t = time.perf_counter()
    x, u, z, p0 = ca.SX.sym("x", n), ca.SX.sym("u"), ca.SX.sym("z"), ca.SX.sym("p0")
    f = ca.vertcat(*[x[i + 1] + ca.sin(x[i]) * (x[i - 1] if i > 0 else 1) for i in range(n - 1)],
                   -sum(x[i] ** 3 for i in range(n)))
    g = ca.DM.zeros(n)
    g[n - 1] = 1
    phi = x[0]
    for _ in range(n - 1):
        phi = ca.cse(ca.jtimes(phi, x, f))
    nn = ca.jtimes(phi, x, g)
    p = p0 * phi
    z_dot = -p0 * nn * (z + p) - p0 * ca.jtimes(phi, x, f + g * u)
    out = ca.cse([phi, nn, p, ca.gradient(p, x), z_dot, z + p])
    seconds = time.perf_counter() - t
    assert len(out) == 6
    return seconds


def _one(n: int) -> None:
    """In a fresh process: the derive and the text of chain-n, imports first (not counted)."""
    import scipy.linalg  # noqa: F401  (imported by the zero dynamics: not the design's time)

    import dobc_sym
    from support.chain import chain_system
    system = chain_system(n)
    derive = dobc_sym.derive     # the package's lazy name: its import (~25 ms) not the time
    t0, c0 = time.perf_counter(), time.process_time()
    design = derive(system)
    t1 = time.perf_counter()
    text = design.to_text()
    t2, c2 = time.perf_counter(), time.process_time()
    assert design.relative_degree == n
    print(t1 - t0, t2 - t1, c2 - c0, len(text))


def in_process(n: int) -> tuple[float, float, float, int]:
    """Wall seconds of the derive and of the text, their CPU seconds, the text's size."""
    out = subprocess.run([sys.executable, __file__, "--one", str(n)], check=True, cwd=ROOT,
                         capture_output=True, text=True, env=ENV).stdout.split()
    return float(out[-4]), float(out[-3]), float(out[-2]), int(out[-1])


def model_file(n: int, folder: Path) -> Path:
    """chainN.toml in ``folder``, written from tests/support/chain.py's system."""
    from support.chain import chain_system

    from dobc_sym.model.write import to_toml
    path = folder / f"chain{n}.toml"
    path.write_text(to_toml(chain_system(n)))
    return path


def command(path: Path) -> tuple[float, float]:
    """Wall and CPU seconds of ``dobc-sym derive chainN.toml`` (its whole process)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "dobc_sym", "derive", str(path)], check=True, cwd=ROOT,
                   stdout=subprocess.DEVNULL, env=ENV)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def measure(n: int, folder: Path, rounds: int) -> dict[str, list[float]]:
    """``rounds`` interleaved rounds of the in-process run, the CasADi peer and the command."""
    path = model_file(n, folder)
    command(path)                                   # warm-up: file cache, bytecode caches
    keys = ("derive", "text", "cpu", "peer", "command", "command cpu", "ratio")
    runs: dict[str, list[float]] = {key: [] for key in keys}
    for _ in range(rounds):
        derive, text, cpu, size = in_process(n)
        cmd, cmd_cpu = command(path)
        for key, value in zip(keys, (derive, text, cpu, casadi_peer(n), cmd, cmd_cpu,
                                     cmd / (derive + text))):
            runs[key].append(value)
    runs["size"] = [size]
    return runs


def main(sizes: list[int], rounds: int) -> None:
    print(f"best of {rounds} interleaved rounds (fresh processes, wall clock)")
    print(f"{'n':>3} {'derive s':>9} {'CasADi s':>9} {'ratio':>6} {'text s':>7} {'text kB':>8} "
          f"{'command s':>10} {'cmd/(derive+text)':>18} {'median':>7} {'CPU':>6}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            runs = measure(n, Path(tmp), rounds)
            derive, peer, text, cmd = (min(runs[k]) for k in ("derive", "peer", "text",
                                                                "command"))
            print(f"{n:3d} {derive:9.3f} {peer:9.3f} {derive / peer:5.2f}x {text:7.3f} "
                  f"{runs['size'][0] / 1000:8.0f} {cmd:10.3f} {cmd / (derive + text):17.2f}x "
                  f"{statistics.median(runs['ratio']):6.2f}x "
                  f"{min(runs['command cpu']) / min(runs['cpu']):5.2f}x", flush=True)
    print("targets: derive within 1.5x of CasADi; the command within 2x of the in-process time")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--one":
        _one(int(sys.argv[2]))
    else:
        args = sys.argv[1:]
        rounds = 3
        if "--rounds" in args:
            i = args.index("--rounds")
            rounds = int(args[i + 1])
            del args[i:i + 2]
        main([int(a) for a in args] or [12, 16, 20], rounds)
