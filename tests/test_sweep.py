"""Monte Carlo says what it varies and scales out (#23 items 3 and 6, #25 item 6).

The DC motor of test_batch.py: L i' = -R i - K omega + u + w, J omega' = K i - b omega,
y = omega, alpha = kp (r - omega) + 0.9 R i, r = 10, a 0.5 V load step at 1 s.  kp is a
controller gain: the true plant does not use it.  At rest i = b omega/K, and

- with the observer (it removes w; the plant nominal): alpha = R i + K omega, so
  kp (r - omega) = (0.1 R b/K + K) omega = 0.052 omega, omega = kp r/(kp + 0.052) and the
  error r - omega = 10 * 0.052/(kp + 0.052);
- under the baseline alone: kp (r - omega) + w = 0.052 omega, omega = (kp r + w)/(kp + 0.052),
  error = (0.52 - 0.5)/(kp + 0.052) = 0.02/(kp + 0.052),

with kp the controller's value: re-binding the design's kp changes exactly these.
"""
import io
import json
import warnings

import numpy as np
import pytest

import dobc_sym
from dobc_sym.cli import main
from dobc_sym.sim import design_parameter_samples, parameter_samples, simulate, simulate_batch
from dobc_sym.sim import parallel, vary

from test_batch import MOTOR, NOMINAL, SPREAD
from test_simulate import TRIPLE


@pytest.fixture(scope="module")
def motor(tmp_path_factory):
    path = tmp_path_factory.mktemp("motor") / "motor.toml"
    path.write_text(MOTOR)
    return dobc_sym.derive(dobc_sym.load_model(path))


def test_varying_a_controller_gain_in_the_plant_is_an_error(motor, write_model, capsys):
    # kp enters alpha only: as a plant parameter it would change nothing (min = median = max)
    with pytest.raises(dobc_sym.ModelError, match=r"--vary kp: kp is used by the controller, "
                                                  r"not by the true plant .*--vary-design kp=0.5"):
        parameter_samples(motor, 4, {"kp": 0.5})
    # R enters f (the plant) and, at its design value, the observer and alpha (0.9 R i)
    assert vary.users(motor)["R"] == {"plant", "observer", "controller"}
    assert vary.users(motor)["kp"] == {"controller"}
    path = write_model(MOTOR)
    assert main(["simulate", str(path), "--monte-carlo", "4", "--vary", "kp=0.5"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--vary kp: kp is used by the controller" in err
    assert main(["simulate", str(path), "--vary-design", "kp=0.5"]) == 2
    assert "give --monte-carlo N too" in capsys.readouterr().err


def test_a_design_gain_is_rebound_per_run_by_hand(motor):
    rows = design_parameter_samples(motor, 3, {"kp": 0.5}, seed=0)
    kp = rows[:, 5]
    # only kp moves, within +-50 % of 0.5; everything else (and p0, last) keeps its value
    assert np.all((kp >= 0.25) & (kp <= 0.75)) and np.ptp(kp) > 0
    assert np.array_equal(rows[:, :5], np.tile(NOMINAL[:5], (3, 1)))
    assert np.all(rows[:, 6] == 0.05)
    batch = simulate_batch(motor, [NOMINAL] * 3, design_samples=rows, settle_time=15.0,
                           progress=False, jobs=1)
    got = batch.measures["dobc"]["peak_error_after_settle"]
    assert got == pytest.approx(10 * 0.052 / (kp + 0.052), rel=1e-4)
    base = batch.measures["baseline"]["peak_error_after_settle"]
    assert base == pytest.approx(0.02 / (kp + 0.052), rel=1e-3)
    # the plant's samples of a seed are not changed by asking for the design's
    assert np.array_equal(parameter_samples(motor, 5, SPREAD, seed=3)[:, 0],
                          parameter_samples(motor, 5, SPREAD, seed=3)[:, 0])


def test_what_a_rebound_design_keeps_at_nominal(motor):
    # n(x) = L_g2 L_f h = (K/J)(1/L): n0 and what rests on it hold for K, J, L, not for kp
    held = vary.held_at_nominal(motor, ["K", "kp", "J"])
    assert held["kp"] == []
    assert held["K"] == held["J"] == ["n0", "the estimation error bound (7)",
                                      "the estimate's settling time"]
    desc = vary.described(motor, {"R": 0.2}, {"kp": 0.5})
    assert desc["plant"]["R"]["range"] == [0.8, 1.2]
    assert desc["design"]["kp"]["range"] == [0.25, 0.75]
    assert "re-bound" in desc["design_binding"]


def test_the_same_seed_gives_the_same_runs_on_one_core_many_and_dask(motor):
    distributed = pytest.importorskip("dask.distributed")
    samples = parameter_samples(motor, 40, SPREAD, seed=0)
    kw = dict(progress=False, t_final=5.0)
    outs = {}
    with pytest.warns(dobc_sym.DivergenceWarning):
        for name, extra in (("one", {"jobs": 1}), ("two", {"jobs": 2}),
                            ("threads", {"jobs": 1, "threads": 2})):
            csv = io.StringIO()
            outs[name] = (simulate_batch(motor, samples, runs_csv=csv, **extra, **kw),
                          csv.getvalue())
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                      dashboard_address=None) as cluster, \
                distributed.Client(cluster) as client:
            csv = io.StringIO()
            outs["dask"] = (simulate_batch(motor, samples, scheduler=client, runs_csv=csv,
                                           **kw), csv.getvalue())
    ref, ref_csv = outs["one"]
    # baseline runs with R < 0.9 R0 - L b/J = 0.89 grow (test_batch.py): some diverge here
    assert ref.diverged["baseline"].any() and not ref.diverged["dobc"].any()
    for name, (batch, text) in outs.items():
        assert text == ref_csv, name
        for tag in ("dobc", "baseline"):
            for k, v in batch.measures[tag].items():
                assert np.array_equal(v, ref.measures[tag][k], equal_nan=True), (name, k)
            assert np.array_equal(batch.envelope[tag]["median"], ref.envelope[tag]["median"])
    # the CSV: one line per run in run order, its values the batch's
    lines = ref_csv.splitlines()
    assert len(lines) == 41 and [int(l.split(",")[0]) for l in lines[1:]] == list(range(40))
    head = lines[0].split(",")
    assert head[:3] == ["run", "plant.R", "plant.L"]
    row = lines[7].split(",")
    assert float(row[head.index("plant.R")]) == samples[6, 0]
    assert float(row[head.index("peak_error_with_observer")]) == \
        ref.measures["dobc"]["peak_error"][6]
    assert row[head.index("diverged_without_observer")] == str(int(ref.diverged["baseline"][6]))


class _Counting:
    """A run Function that counts its calls (and its mapped calls)."""

    def __init__(self, fn):
        self.fn, self.calls, self.maps, self.buffered = fn, 0, 0, 0

    def __call__(self, *args):
        self.calls += 1
        return self.fn(*args)

    def map(self, *args):
        self.maps += 1
        return self.fn.map(*args)

    def buffer(self):          # a run through the Function's buffer (parallel._runner)
        buf, run = self.fn.buffer()

        def counted():
            self.calls += 1
            self.buffered += 1
            run()
        return buf, counted

    def __getattr__(self, name):        # its sizes and sparsities: the Function's
        return getattr(self.fn, name)


def test_a_failed_run_costs_its_own_call_not_its_chunks(motor):
    # the real thing: the motor's baseline run fails for a strongly unstable R
    from dobc_sym.sim.continuous import _Model, _param_vectors
    from dobc_sym.sim.scenario import scenario_from_table
    model = _Model(motor, scenario_from_table(motor.system, motor.system.simulation))
    _, ctrl = _param_vectors(motor, None)
    fn = _Counting(model.run_fn("baseline", 1.0, 1.0))
    P = np.tile(np.concatenate([NOMINAL, ctrl]).reshape(-1, 1), (1, 8))
    P[0, 3] = -50.0        # R = -50: trace 5090/s, the integrator gives up
    X0 = np.tile(model.initial_state(P[:, 0]).reshape(-1, 1), (1, 8))
    out = parallel.evaluate(fn, X0, P)
    assert fn.calls == 8 and fn.maps == 0      # each run once; before: a map, then 8 calls
    stats = out[0]
    assert np.isnan(stats[:, 3]).all() and np.isfinite(np.delete(stats, 3, axis=1)).all()
    fn2 = _Counting(fn.fn)
    out2 = parallel.evaluate(fn2, X0, P, threads=2)
    # mapped over threads: a failing map is halved until the failed run is alone: runs 0-7
    # fail, 0-3 fail and 4-7 pass, 0-1 pass and 2-3 fail, then runs 2 and 3 one call each
    assert fn2.maps == 5 and fn2.calls == 2
    assert np.array_equal(out2[0], stats, equal_nan=True)


def test_a_chunk_runs_through_one_buffer_with_the_numbers_of_single_calls(motor):
    # the work vectors of a run are allocated once a chunk (#25 item 6): every run through the
    # Function's buffer, none by a call, and each output the bytes a call of that run gives
    from dobc_sym.sim.continuous import _Model, _param_vectors
    from dobc_sym.sim.scenario import scenario_from_table
    model = _Model(motor, scenario_from_table(motor.system, motor.system.simulation))
    _, ctrl = _param_vectors(motor, None)
    fn = _Counting(model.run_fn("baseline", 1.0, 1.0))
    P = np.tile(np.concatenate([NOMINAL, ctrl]).reshape(-1, 1), (1, 6))
    P[0] *= [1.0, 0.8, 1.2, 1.0, 0.95, 1.1]        # R varies: each run its own numbers
    P[0, 3] = -50.0                                # and run 3 fails (NaN)
    X0 = np.tile(model.initial_state(P[:, 0]).reshape(-1, 1), (1, 6))
    out = parallel.evaluate(fn, X0, P)
    assert fn.buffered == 6 and fn.calls == 6
    for j in (0, 1, 2, 4, 5):
        for got, want in zip(out, fn.fn(X0[:, j], P[:, j])):
            assert np.array_equal(got[:, j], np.array(want)[:, 0])
    assert np.isnan(out[0][:, 3]).all() and not np.array_equal(out[0][:, 1], out[0][:, 2])
    # an output with a structural zero: no buffer (it holds nonzeros only), calls as before
    import casadi as ca
    x, p = ca.MX.sym("x", 2), ca.MX.sym("p", 1)
    sparse = ca.Function("f", [x, p], [ca.vertcat(x[0] * p, ca.MX(1, 1)), x[1] + p])
    got = parallel.evaluate(sparse, np.array([[1.0, 2.0], [0.5, 0.0]]), np.array([[3.0, 5.0]]))
    assert np.array_equal(got[0], [[3.0, 10.0], [0.0, 0.0]])      # x_1 p and the zero
    assert np.array_equal(got[1], [[3.5, 5.0]])                    # x_2 + p


def test_forked_workers_get_the_functions_without_serialising_them(motor, monkeypatch):
    # #25 item 6: serialising the two run Functions and deserialising them in each worker cost
    # ~0.1 s each on Duffing; a forked worker inherits them, so nothing is serialised
    import multiprocessing
    if "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("no fork on this platform: the workers get CasADi's bytes")
    samples = parameter_samples(motor, 8, SPREAD, seed=1)
    kw = dict(progress=False, t_final=2.0)
    one = simulate_batch(motor, samples, jobs=1, **kw)

    def refused(fns):
        raise AssertionError("serialised")
    monkeypatch.setattr(parallel, "payload", refused)
    two = simulate_batch(motor, samples, jobs=2, **kw)
    for tag in ("dobc", "baseline"):
        for k, v in two.measures[tag].items():
            assert np.array_equal(v, one.measures[tag][k], equal_nan=True), k


def test_the_progress_bar_says_the_time_left():
    stream = io.StringIO()
    bar = parallel.Progress(40, True, stream)
    bar.start -= 2.0                    # 2 s for the first 10 runs: 6 s left for 30
    bar.last -= 1.0
    bar.update(10)
    bar.update(40)
    bar.close()
    text = stream.getvalue()
    assert "10/40 runs, 6 s left" in text and text.rstrip().endswith("40/40 runs")
    assert parallel.Progress(5, False, stream).update(5) is None


def test_cli_streams_the_runs_and_checks_jobs(write_model, tmp_path, capsys):
    path = write_model(MOTOR)
    runs, js = tmp_path / "runs.csv", tmp_path / "o.json"
    assert main(["simulate", str(path), "--monte-carlo", "6", "--jobs", "0"]) == 2
    assert "--jobs must be a positive number" in capsys.readouterr().err
    assert not runs.exists()
    assert main(["simulate", str(path), "--monte-carlo", "6", "--t-final", "3", "--jobs", "2",
                 "--runs-csv", str(runs), "--json", str(js), "--vary-design", "kp=0.5"]) == 0
    lines = runs.read_text().splitlines()
    assert len(lines) == 7 and "design.kp" in lines[0].split(",")
    mc = json.loads(js.read_text())["monte_carlo"]
    assert mc["varied"]["design"]["kp"]["relative_spread"] == 0.5
    assert set(mc["varied"]["plant"]) == {"R", "L", "K", "J", "b"}
    assert mc["runs"] == 6


def test_stopping_a_diverged_run_changes_no_summary(motor, monkeypatch):
    """A run is stopped once some |x_i| passes STOP times its divergence limit (#25 item 6:
    a diverging run cost CVODES its step limit); the runs below it give the same bytes, and
    the summary is the same as without stopping."""
    import dobc_sym.sim.batch as batch_module
    samples = parameter_samples(motor, 40, SPREAD, seed=0)
    with pytest.warns(dobc_sym.DivergenceWarning):
        stopped = simulate_batch(motor, samples, progress=False, jobs=1)
        monkeypatch.setattr(batch_module, "STOP", np.inf)
        grinding = simulate_batch(motor, samples, progress=False, jobs=1)
    assert json.dumps(stopped.spread()) == json.dumps(grinding.spread())
    for tag in ("dobc", "baseline"):
        assert np.array_equal(stopped.diverged[tag], grinding.diverged[tag])
        keep = ~grinding.diverged[tag]
        for k, v in stopped.measures[tag].items():
            assert np.array_equal(v[keep], grinding.measures[tag][k][keep])
    # the baseline's diverging runs (R < 0.89: test_batch.py's closed form) were stopped
    assert stopped.diverged["baseline"].sum() > 0
    assert np.isnan(stopped.measures["baseline"]["peak_error"][stopped.diverged["baseline"]]).all()


def test_a_long_batch_keeps_its_envelope_samples_on_disk_with_the_same_result(motor,
                                                                               monkeypatch):
    import dobc_sym.sim.batch as batch_module
    samples = parameter_samples(motor, 6, {"R": 0.05}, seed=1)   # R >= 0.95: none diverges
    memory = simulate_batch(motor, samples, progress=False, jobs=1, t_final=3.0)
    monkeypatch.setattr(batch_module, "IN_MEMORY", 0)            # every batch "long"
    disk = simulate_batch(motor, samples, progress=False, jobs=1, t_final=3.0)
    for tag in ("dobc", "baseline"):
        for k in ("min", "median", "max"):
            assert np.array_equal(disk.envelope[tag][k], memory.envelope[tag][k])
    # the envelope is over the runs: at t = 0 every run starts at the error h - r = 0 - 10
    assert memory.envelope["dobc"]["max"][0] == memory.envelope["dobc"]["min"][0] == -10.0


def test_a_design_parameter_the_scenario_uses_is_not_varied_alone(motor):
    # the disturbance 0.1*kp is computed once at the model's kp: varying the design's kp
    # would change the loop's w but not the w the runs are measured against
    from dobc_sym.sim.scenario import scenario_for
    scenario = scenario_for(motor, None, {"disturbance": {"expression": "0.1*kp"}})
    assert vary.users(motor, scenario)["kp"] == {"controller", "scenario"}
    with pytest.raises(dobc_sym.ModelError, match="--vary-design kp: kp is used by the "
                                                  "scenario's references or disturbance too"):
        design_parameter_samples(motor, 3, {"kp": 0.5}, scenario=scenario)
    rows = design_parameter_samples(motor, 3, {"kp": 0.5})
    with pytest.raises(dobc_sym.ModelError, match="design_samples vary kp, which the scenario"):
        simulate_batch(motor, [NOMINAL] * 3, scenario, design_samples=rows, progress=False)


def test_a_measure_without_a_sample_in_its_window_is_an_empty_cell(motor):
    # t_final = 0.01 s: the estimate settles in 5/(p0 n0) = 5/250 = 0.02 s and the loop's
    # transient (its slowest pole decays at 5.5/s) lasts longer still: neither window has a
    # sample, the summary says null and the CSV leaves the cells empty
    csv = io.StringIO()
    batch = simulate_batch(motor, [NOMINAL] * 2, progress=False, jobs=1, t_final=0.01,
                           dt=0.005, runs_csv=csv)
    assert batch.measures["dobc"]["peak_estimation_error"] is None
    assert batch.measures["dobc"]["peak_error_after_settle"] is None
    head, row = (line.split(",") for line in csv.getvalue().splitlines()[:2])
    cell = dict(zip(head, row))
    assert cell["peak_estimation_error_with_observer"] == ""
    assert cell["peak_error_after_settle_without_observer"] == ""
    assert float(cell["peak_error_with_observer"]) == 10.0     # r - 0 at the start


def test_each_run_keeps_its_own_result_whatever_the_chunks_and_workers(motor, monkeypatch):
    """#25 item 6: the runs of a chunk are computed off the main thread, with the profiling
    timer armed.  Whatever the chunk size (1, 4: uneven, the default) and wherever the chunks
    go (this process, two workers, CasADi threads), run i is sample i's: its divergence is the
    closed form's (test_batch.py: the baseline grows iff R < 0.9 R0 - L b/J), its measures
    are simulate()'s for that sample, and every configuration gives the same bytes."""
    import dobc_sym.sim.batch as batch_module
    from test_batch import baseline_trace
    samples = parameter_samples(motor, 23, SPREAD, seed=3)
    trace = baseline_trace(samples)
    grows = trace > 0
    assert 0 < grows.sum() < 23 and np.abs(trace / 2).min() * 20.0 > 1.8   # decided by it
    outs = {}
    with pytest.warns(dobc_sym.DivergenceWarning):
        for chunk in (1, 4, parallel.CHUNK):
            monkeypatch.setattr(batch_module, "CHUNK", chunk)
            for name, kw in (("one", {"jobs": 1}), ("two", {"jobs": 2}),
                             ("threads", {"jobs": 1, "threads": 2})):
                outs[chunk, name] = simulate_batch(motor, samples, progress=False, **kw)
    ref = outs[parallel.CHUNK, "one"]
    for key, batch in outs.items():
        assert np.array_equal(batch.diverged["baseline"], grows), key
        assert not batch.diverged["dobc"].any(), key
        for tag in ("dobc", "baseline"):
            for k, v in batch.measures[tag].items():
                assert v.tobytes() == ref.measures[tag][k].tobytes(), (key, tag, k)
    # runs at the chunks' edges (4 | 4 ... | 3, 16 | 7), each the single simulation of its row
    for i in (0, 3, 4, 15, 16, 22):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", dobc_sym.DivergenceWarning)   # the baseline's
            one = simulate(motor, plant_params=samples[i]).summary()
        got = ref.measures["dobc"]["peak_error"][i]
        assert got == pytest.approx(one["peak_error_with_observer"], rel=1e-9), i
        if not grows[i]:
            assert ref.measures["baseline"]["peak_error"][i] == pytest.approx(
                one["peak_error_without_observer"], rel=1e-9), i


def test_ctrl_c_stops_a_batch_instead_of_failing_a_run(motor):
    """Before #25 item 6 the runs went in the main thread, where CasADi answered a Ctrl-C by
    failing the run under way: it was counted as diverged (NaN) and the batch went on to its
    end (300 runs: ~5 s).  Now the batch raises KeyboardInterrupt (the CLI: "interrupted")."""
    import signal
    import threading
    samples = parameter_samples(motor, 300, SPREAD, seed=0)
    main_thread = threading.main_thread().ident
    threading.Timer(0.5, signal.pthread_kill, (main_thread, signal.SIGINT)).start()
    with pytest.raises(KeyboardInterrupt), warnings.catch_warnings():
        warnings.simplefilter("ignore", dobc_sym.DivergenceWarning)
        simulate_batch(motor, samples, progress=False, jobs=1)


def test_ctrl_c_stops_a_chunk_after_the_run_under_way(motor):
    import signal
    import threading
    from dobc_sym.sim.continuous import _Model, _param_vectors
    from dobc_sym.sim.scenario import scenario_from_table
    model = _Model(motor, scenario_from_table(motor.system, motor.system.simulation))
    _, ctrl = _param_vectors(motor, None)
    fn = _Counting(model.run_fn("dobc", 1.0, 1.0))
    P = np.tile(np.concatenate([NOMINAL, ctrl]).reshape(-1, 1), (1, 6))
    X0 = np.tile(model.initial_state(P[:, 0]).reshape(-1, 1), (1, 6))
    buffer = fn.buffer

    def interrupting():            # the second run is interrupted while it is under way
        buf, run = buffer()

        def call():
            if fn.buffered == 1:
                signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
            run()
        return buf, call
    fn.buffer = interrupting
    with pytest.raises(KeyboardInterrupt):
        parallel.evaluate(fn, X0, P)
    assert fn.buffered == 2        # the run under way ended, none after it began


UNSTABLE = """
states = ["x1"]
[parameters]
a = 1.0
[dynamics]
f  = ["a*x1"]
g1 = ["1"]
g2 = ["1"]
h  = "x1"
[observer]
p0 = 5.0
[controller]
alpha = "-x1/2"
[simulation]
t_final = 60
dt = 0.1
x0 = [0.01]
"""


def test_a_batch_whose_nominal_run_blows_up_still_counts_its_diverged_runs(write_model):
    # x1' = a x1 + u + w, u = -x1/2 - w_hat, w_hat = z + 5 x1, w = 0.  By hand:
    # w_hat' = -5 w_hat + 5 (a - 1) x1 (the observer sees (a - 1) x1 as its disturbance), so
    # with the observer the loop is [[a - 1/2, -1], [5 (a - 1), -5]]: a = 1 has the pole +1/2,
    # a = 0.2 has det = -2.5 < 0, a pole at +0.436: both diverge; without it x1' = (a - 1/2) x1:
    # a = 1 diverges (0.01 e^30 = 1.07e11 at 60 s), a = 0.2 decays.  The nominal run (a = 1)
    # blows up, so it is no yardstick: before, its 1e11 peak was every run's scale and nothing
    # counted as diverged.
    design = dobc_sym.derive(dobc_sym.load_model(write_model(UNSTABLE)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = simulate_batch(design, [[1.0], [0.2]], jobs=1)
    assert result.diverged["dobc"].tolist() == [True, True]
    assert result.diverged["baseline"].tolist() == [True, False]



#: the review's chain3b.toml: test_simulate's triple integrator with its input gain b
TRIPLE_B = TRIPLE.replace("[dynamics]", "[parameters]\nb = 1.0\n[dynamics]").replace(
    'g1 = ["0", "0", "1"]', 'g1 = ["0", "0", "b"]')


def test_a_stable_batch_whose_states_pass_the_factor_counts_no_divergence(write_model):
    # the review's chain3b.toml: x3' = b u + w under feedback linearisation with poles -25 (x3)
    # designed at b = 1.  Nominally x3 = a^3 t (1 - a t/2) e^(-a t) peaks at 144 (a = 25: 100
    # times the scenario's size 1) and returns to 0.  The baseline at plant b has the
    # characteristic polynomial s^3 + 75 b s^2 + 1875 b s + 15625 b, Hurwitz for b > 1/9
    # (75 b * 1875 b > 15625 b): no run diverges.  Before, every run did.
    design = dobc_sym.derive(dobc_sym.load_model(write_model(TRIPLE_B)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = simulate_batch(design, [[0.95], [1.0], [1.05]], jobs=1)
    assert not result.diverged["dobc"].any() and not result.diverged["baseline"].any()
