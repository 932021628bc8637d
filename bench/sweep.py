"""Monte-Carlo throughput (#23 item 6, #25 item 6): the Duffing scenario (examples/duffing.toml,
30 s, the default spread: m, c, f1, f3, kt uniform within ±20 %), each run a pair of closed
loops (with the observer and under the baseline alone) through CVODES.

Printed, all measured in this one run:

* runs per second of ``simulate_batch`` on 1 core (``jobs=1``), on every core (worker
  processes, the default) and on a Dask LocalCluster of one single-threaded worker process per
  core (started before the clock: its start-up is printed apart), at 10² and 10³ runs
  (``--large``: 10⁴ too), and how the time grows with the number of runs;
* the physical-limit reference: the generated C step (``dobc-sym generate --target c``, the
  default discretization) driving a compiled fixed-step RK4 plant of Duffing written in C (dt
  1 ms: 30 000 steps a loop, both loops a run, the same samples), in one process and in one
  process per core; and the ratio of the Monte Carlo's throughput to it (target ≥ 0.5),
  from the best of :data:`ROUNDS` rounds of each on every core, measured in turn.
  Its accuracy is not CVODES's: the median relative difference of the peak errors is printed.

Run: python bench/sweep.py [--large]
"""
from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path[:0] = [str(ROOT)]

import numpy as np  # noqa: E402

import dobc_sym  # noqa: E402
from dobc_sym.sim import parameter_samples, simulate_batch  # noqa: E402
from dobc_sym.sim.parallel import cores  # noqa: E402

SPREAD = {k: 0.2 for k in ("m", "c", "f1", "f3", "kt")}

DRIVER = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "duffing_dobc.h"

/* the true plant: x1' = x2, x2' = (-c x2 - f1 x1 - f3 x1^3 + kt u + w)/m */
static void plant(const double *q, const double x[2], double u, double w, double d[2]) {
    d[0] = x[1];
    d[1] = (-q[1] * x[1] - q[2] * x[0] - q[3] * x[0] * x[0] * x[0] + q[4] * u + w) / q[0];
}

static double load(double t) {      /* examples/duffing.toml's table, flat beyond it */
    static const double T[] = {0.0, 10.0, 20.0, 25.0, 30.0}, W[] = {0.0, 40.0, 40.0, 20.0, 20.0};
    if (t <= T[0]) return W[0];
    for (int i = 1; i < 5; i++)
        if (t <= T[i]) return W[i - 1] + (W[i] - W[i - 1]) * (t - T[i - 1]) / (T[i] - T[i - 1]);
    return W[4];
}

/* one closed loop: the control held over each step of dt, RK4 on the plant; peak |x1| */
static double run(const double *q, int observer, double dt, int steps) {
    duffing_params p;
    duffing_state s;
    duffing_params_default(&p);
    double x[2] = {0.0, 0.0}, r[1] = {0.0}, u = 0.0, w_hat = 0.0, peak = 0.0;
    duffing_init(&s, x, &p);
    for (int k = 0; k < steps; k++) {
        double t = k * dt;
        if (observer) duffing_dobc_step(&s, x, r, k ? dt : 0.0, &p, &u, &w_hat);
        else u = duffing_control(x, 0.0, r, &p);     /* alpha: beta times w_hat = 0 */
        double k1[2], k2[2], k3[2], k4[2], y[2];
        double wa = load(t), wm = load(t + dt / 2), wb = load(t + dt);
        plant(q, x, u, wa, k1);
        y[0] = x[0] + dt / 2 * k1[0]; y[1] = x[1] + dt / 2 * k1[1];
        plant(q, y, u, wm, k2);
        y[0] = x[0] + dt / 2 * k2[0]; y[1] = x[1] + dt / 2 * k2[1];
        plant(q, y, u, wm, k3);
        y[0] = x[0] + dt * k3[0]; y[1] = x[1] + dt * k3[1];
        plant(q, y, u, wb, k4);
        x[0] += dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]);
        x[1] += dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]);
        if (fabs(x[0]) > peak) peak = fabs(x[0]);
    }
    return peak;
}

int main(int argc, char **argv) {   /* samples.bin start count: peak errors of both loops */
    FILE *f = fopen(argv[1], "rb");
    long start = atol(argv[2]), count = atol(argv[3]);
    double q[7];
    fseek(f, start * 7 * sizeof(double), SEEK_SET);
    for (long i = 0; i < count; i++) {
        if (fread(q, sizeof(double), 7, f) != 7) return 1;
        printf("%.17g %.17g\n", run(q, 1, 1e-3, 30000), run(q, 0, 1e-3, 30000));
    }
    fclose(f);
    return 0;
}
"""


#: system CPU seconds of this process's batches on 1 core, by size: on this kernel nearly all of
#: it is the clock() CasADi calls around every right-hand side and Jacobian CVODES evaluates
#: (OracleFunction::calc_function times each one, unconditionally in CasADi 3.7: print_time
#: and record_time do not turn it off), CLOCK_PROCESS_CPUTIME_ID having no vDSO fast path;
#: about half as dear per call with the profiling timer armed (dobc_sym/sim/native.py)
SYSTEM: dict = {}

#: rounds of the 2-core figures the ratio is taken from (the Monte Carlo and the reference in
#: turn, the best of each)
ROUNDS = 3


def timed_batch(design, samples, **kw) -> tuple[float, float, object]:
    """(wall seconds, CPU seconds of this process, the batch)."""
    t, c = time.perf_counter(), time.process_time()
    s = resource.getrusage(resource.RUSAGE_SELF).ru_stime
    batch = simulate_batch(design, samples, progress=False, **kw)
    if kw.get("jobs") == 1:
        SYSTEM[samples.shape[0]] = resource.getrusage(resource.RUSAGE_SELF).ru_stime - s
    return time.perf_counter() - t, time.process_time() - c, batch


def monte_carlo(design, sizes: list[int]) -> dict:
    """{(executor, runs): seconds}, and the batches of the largest size (for the reference)."""
    from dask.distributed import Client, LocalCluster
    n = cores()
    t = time.perf_counter()
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    client = Client(cluster)
    startup = time.perf_counter() - t
    out, cpu, batches = {}, {}, {}
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # the diverging baselines are expected
        for runs in sizes:
            samples = parameter_samples(design, runs, SPREAD, seed=0, max_runs=runs)
            for name, kw in (("1 core", {"jobs": 1}), (f"{n} cores", {}),
                             (f"Dask LocalCluster ({n} workers)", {"scheduler": client})):
                out[name, runs], cpu[name, runs], batches[name] = timed_batch(
                    design, samples, max_runs=runs, **kw)
    client.close()
    cluster.close()
    return {"times": out, "cpu": cpu, "startup": startup, "batch": batches["1 core"],
            "samples": samples}


def reference(design, samples: np.ndarray, tmp: Path) -> dict | None:
    """Seconds of the C reference over ``samples`` in one process and in one per core, and
    its peak errors (None without a C compiler)."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return None
    for name, data in dobc_sym.generate(design, "c").items():
        (tmp / name).write_bytes(data)
    (tmp / "driver.c").write_text(DRIVER)
    exe = tmp / "driver"
    subprocess.run([cc, "-O2", "-o", str(exe), str(tmp / "driver.c"),
                    str(tmp / "duffing_dobc.c"), "-I", str(tmp), "-lm"], check=True)
    path = tmp / "samples.bin"
    np.ascontiguousarray(samples, dtype=np.float64).tofile(path)
    runs, n = samples.shape[0], cores()
    cpu_s = {}

    def go(parts: int) -> tuple[float, np.ndarray]:
        bounds = np.linspace(0, runs, parts + 1).astype(int)
        cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        procs = [subprocess.Popen([str(exe), str(path), str(a), str(b - a)],
                                  stdout=subprocess.PIPE, text=True)
                 for a, b in zip(bounds[:-1], bounds[1:])]
        outs = [p.communicate()[0] for p in procs]
        dt = time.perf_counter() - t
        cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu_s[parts] = cpu1.ru_utime + cpu1.ru_stime - cpu0.ru_utime - cpu0.ru_stime
        return dt, np.array([[float(v) for v in line.split()]
                             for o in outs for line in o.splitlines()])

    one, peaks = go(1)
    many, _ = go(n)
    return {"1 core": one, f"{n} cores": many, "peaks": peaks, "cpu": cpu_s[1],
            "again": lambda: go(n)[0]}


def rounds(design, samples: np.ndarray, ref: dict, first: float) -> tuple[list, list]:
    """Seconds of the Monte Carlo and of the reference on every core, each ROUNDS times in
    turn (the first round the figures already measured): the load that other processes put
    on the shared cores changes from second to second, and alternating exposes both to it
    alike."""
    import warnings
    n = cores()
    ours, theirs = [first], [ref[f"{n} cores"]]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # the diverging baselines are expected
        for _ in range(ROUNDS - 1):
            ours.append(timed_batch(design, samples, max_runs=samples.shape[0])[0])
            theirs.append(ref["again"]())
    return ours, theirs


def main() -> None:
    sizes = [100, 1000] + ([10_000] if "--large" in sys.argv else [])
    design = dobc_sym.derive(dobc_sym.load_model(ROOT / "examples" / "duffing.toml"))
    n = cores()
    mc = monte_carlo(design, sizes)
    times = mc["times"]
    print(f"Monte Carlo of examples/duffing.toml (30 s, two closed loops a run, CVODES), "
          f"{n} cores; Dask LocalCluster start-up {mc['startup']:.1f} s (not counted)")
    names = list(dict.fromkeys(k[0] for k in times))
    for name in names:
        row = "  ".join(f"{runs:>6} runs {times[name, runs]:7.2f} s "
                        f"{runs / times[name, runs]:7.1f} runs/s" for runs in sizes)
        print(f"  {name:30s} {row}")
    big = sizes[-1]
    base = times["1 core", big]
    for name in names[1:]:
        print(f"  speed-up of {name} over 1 core at {big} runs: {base / times[name, big]:.2f}x")
    for name in names:
        growth = times[name, sizes[-1]] / times[name, sizes[0]]
        print(f"  {name}: {sizes[-1] // sizes[0]}x the runs take {growth:.2f}x the time")
    with tempfile.TemporaryDirectory() as tmp:
        ref = reference(design, mc["samples"], Path(tmp))
        if ref is None:
            print("physical-limit reference: no C compiler found (gcc or cc): not measured")
            return
        ours, theirs = rounds(design, mc["samples"], ref, times[f"{n} cores", big])
    print(f"physical-limit reference: generated C step + compiled RK4 plant (dt 1 ms), "
          f"{big} runs")
    for name in ("1 core", f"{n} cores"):
        print(f"  {name:30s} {ref[name]:7.2f} s {big / ref[name]:9.1f} runs/s")
    print(f"  {ROUNDS} rounds on {n} cores in turn, seconds: Monte Carlo "
          f"{', '.join(f'{v:.2f}' for v in ours)}; reference "
          f"{', '.join(f'{v:.2f}' for v in theirs)}")
    print(f"  Monte Carlo on {n} cores / reference on {n} cores: {min(theirs) / min(ours):.3f} "
          f"(target >= 0.5; the best round of each; round by round "
          f"{', '.join(f'{b / a:.3f}' for a, b in zip(ours, theirs))})")
    cpu = mc["cpu"]      # CPU time, not wall: what the load of other processes does not change
    marginal = (cpu["1 core", big] - cpu["1 core", sizes[0]]) / (big - sizes[0])
    per_ref = ref["cpu"] / big
    print(f"  CPU per run on 1 core: Monte Carlo {marginal * 1e3:.2f} ms (beyond the set-up), "
          f"reference {per_ref * 1e3:.2f} ms: ratio of throughputs {per_ref / marginal:.3f}")
    system = (SYSTEM[big] - SYSTEM[sizes[0]]) / (big - sizes[0])
    print(f"  of the Monte Carlo's CPU per run, system time {system * 1e3:.2f} ms "
          f"({system / marginal:.0%}: CasADi's clock() around each evaluation CVODES asks for); "
          f"without it the ratio would be {per_ref / (marginal - system):.3f}")
    b = mc["batch"]
    ok = ~b.diverged["dobc"] & np.isfinite(ref["peaks"][:, 0])
    rel = np.abs(ref["peaks"][ok, 0] / b.measures["dobc"]["peak_error"][ok] - 1)
    print(f"  the reference's peak errors with the observer against CVODES's: median "
          f"relative difference {np.median(rel):.1e} over {int(ok.sum())} runs")


if __name__ == "__main__":
    main()
