"""Cold start (#25 item 5): `dobc-sym derive examples/duffing.toml` against `import sympy`.

Each measurement is a fresh interpreter (wall clock of the whole process), the commands
interleaved so that the machine's load falls on both alike; best and median of k rounds.
Target: derive within 1.2x of `import sympy`.  A third line measures the floor every sympy
program pays beyond the import: the first sum of three terms makes sympy import its tensor and
combinatorics modules (sympy.core.add.Add.flatten imports sympy.tensor.tensor on first use).
A fourth, `import sympy` with the cyclic collector paused over it and its objects frozen after
(what the command does at start, dobc_sym/heap.py: ~1/3 of a plain `import sympy` is passes of
the collector, and the one at exit, that free nothing), and the ratio of derive to it: the
part of the command's time that is dobc-sym's own.
Every process runs with bytecode caches, as an installed package does.
Run: python bench/cold_start.py [--rounds K]
"""
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

COMMANDS = {
    "dobc-sym derive duffing": [sys.executable, "-m", "dobc_sym", "derive",
                                os.path.join("examples", "duffing.toml")],
    "import sympy": [sys.executable, "-c", "import sympy"],
    "import sympy + first sum": [sys.executable, "-c",
                                 "import sympy; x, y = sympy.symbols('x y'); x + y + 1"],
    # what the command does at start (dobc_sym/heap.py): the import with the cyclic collector
    # paused, its objects then frozen out of later passes and of the one at exit
    "import sympy, collector paused": [sys.executable, "-c", "import gc; gc.disable(); "
                                       "import sympy; gc.freeze(); gc.enable()"],
}


#: as a user runs it: with bytecode caches (pip writes them at install; the first warm-up run
#: writes them here), whatever this shell's PYTHONDONTWRITEBYTECODE says
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def once(argv: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(argv, cwd=ROOT, check=True, stdout=subprocess.DEVNULL, env=ENV)
    return time.perf_counter() - t


def main() -> None:
    rounds = int(sys.argv[sys.argv.index("--rounds") + 1]) if "--rounds" in sys.argv else 7
    for argv in COMMANDS.values():      # warm the file cache and the .pyc files
        once(argv)
    times = {name: [] for name in COMMANDS}
    for _ in range(rounds):
        for name, argv in COMMANDS.items():
            times[name].append(once(argv))
    base = min(times["import sympy"])
    print(f"cold start, {rounds} interleaved rounds (wall clock of a fresh process)")
    for name, ts in times.items():
        print(f"  {name:31s} best {min(ts):.3f} s  median {statistics.median(ts):.3f} s  "
              f"ratio to import sympy (best) {min(ts) / base:.2f}x")
    paused = min(times["import sympy, collector paused"])
    print(f"  derive against import sympy with the collector paused as the command does: "
          f"{min(times['dobc-sym derive duffing']) / paused:.2f}x")
    print("target: derive within 1.20x of import sympy")


if __name__ == "__main__":
    main()
