"""A co-simulation of the Duffing example for the FMU tests: the plant integrated here (RK4 over
each communication step with the controller's u held, the load of the model's [simulation]
table), the controller either the FMU through FMPy's FMU2Slave or the generated C through
ctypes, driven the same way.  Also run as a script by the sanitizer test (a fresh process with
libasan preloaded): ``python tests/support/fmu_cosim.py FMU_DIR C_LIB``."""
from __future__ import annotations

import ctypes
import sys
from pathlib import Path

import numpy as np

#: the plant's values (examples/duffing.toml) and its load table ([simulation.disturbance])
M, C, F1, F3, KT = 1.0, 5.0, 100.0, 500000.0, 1.0
LOAD_T = (0.0, 10.0, 20.0, 25.0, 30.0)
LOAD_W = (0.0, 40.0, 40.0, 20.0, 20.0)
H = 0.01          # the communication step = the control period [s]
STEPS = 3000      # 30 s


def load(t: float) -> float:
    return float(np.interp(t, LOAD_T, LOAD_W))


def _rate(x, u, t):
    return np.array([x[1], (-C * x[1] - F1 * x[0] - F3 * x[0] ** 3 + KT * u + load(t)) / M])


def plant_step(x, u: float, t: float, h: float):
    """The plant over [t, t + h] with u held: one classical RK4 step."""
    k1 = _rate(x, u, t)
    k2 = _rate(x + h / 2 * k1, u, t + h / 2)
    k3 = _rate(x + h / 2 * k2, u, t + h / 2)
    k4 = _rate(x + h * k3, u, t + h)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


#: the blocks the FMU allocated through the callbacks and has not freed
LIVE: set[int] = set()


def callbacks():
    """FMPy's callbacks, allocating with the process's calloc and free (``CDLL(None)``): under
    a preloaded libasan those are its interceptors, so what the FMU allocates through the
    callbacks is checked too (FMPy's own take libc's, which ASan does not see); and each block
    is counted in :data:`LIVE` (a leak check without LeakSanitizer, which the interpreter's own
    allocations would drown)."""
    from fmpy.fmi2 import (defaultCallbacks, fmi2CallbackAllocateMemoryTYPE,
                           fmi2CallbackFreeMemoryTYPE)

    process = ctypes.CDLL(None)
    process.calloc.argtypes, process.calloc.restype = [ctypes.c_size_t] * 2, ctypes.c_void_p
    process.free.argtypes, process.free.restype = [ctypes.c_void_p], None

    def allocate(n, size):
        block = process.calloc(n, size)
        if block:
            LIVE.add(block)
        return block

    def free(block):
        if block:
            LIVE.remove(block)   # a KeyError: a block freed twice or never allocated here
        process.free(block)

    cb = type(defaultCallbacks)()
    cb.logger = defaultCallbacks.logger          # FMPy's proxy, which formats the arguments
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(allocate)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    cb._keep = (allocate, free)
    return cb


def started(unzipdir, name: str = "dobc"):
    """(the FMU of ``unzipdir`` instantiated and initialised at t = 0, its value references by
    name): the start every co-simulation below makes."""
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(unzipdir))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipdir), instanceName=name,
                    modelIdentifier=md.coSimulation.modelIdentifier)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


def run_fmu(unzipdir, p0: float | None = None, steps: int = STEPS) -> np.ndarray:
    """Rows (t, u, w_hat, w, x1, status): at each communication point the measured state is set,
    u and w_hat read (direct feedthrough), the plant advanced with u held, then fmi2DoStep."""
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(unzipdir)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipdir), instanceName="dobc",
                    modelIdentifier=md.coSimulation.modelIdentifier)
    cb = callbacks()
    fmu.instantiate(callbacks=cb)
    fmu.setupExperiment(startTime=0.0)
    if p0 is not None:
        fmu.setReal([vr["p0"]], [p0])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    x, rows = np.zeros(2), []
    for k in range(steps + 1):
        t = k * H
        fmu.setReal([vr["x1"], vr["x2"], vr["yd"]], [x[0], x[1], 0.0])
        u, w_hat = fmu.getReal([vr["u"], vr["w_hat"]])
        rows.append((t, u, w_hat, load(t), x[0], fmu.getInteger([vr["status"]])[0]))
        if k == steps:
            break
        x = plant_step(x, u, t, H)
        fmu.doStep(t, H)
    fmu.terminate()
    fmu.freeInstance()
    return np.array(rows)


def run_c(lib_path, p0: float = 5.0, steps: int = STEPS) -> np.ndarray:
    """The same rows from the generated C (duffing_init, then duffing_dobc_step with dt = 0 at
    the first sample and H after), through ctypes."""
    lib = ctypes.CDLL(str(lib_path))
    lib.duffing_dobc_step.argtypes = [ctypes.c_void_p] * 3 + [ctypes.c_double] \
        + [ctypes.c_void_p] * 3
    params = (ctypes.c_double * 8)()        # duffing_params: m c f1 f3 kt k0 k1 p0
    lib.duffing_params_default(params)
    params[7] = p0
    state = ctypes.create_string_buffer(1024)   # larger than duffing_state
    xs, r = (ctypes.c_double * 2)(), (ctypes.c_double * 1)()
    u, w_hat = ctypes.c_double(), ctypes.c_double()
    lib.duffing_init(state, xs, params)
    x, rows = np.zeros(2), []
    for k in range(steps + 1):
        t = k * H
        xs[0], xs[1] = x
        rc = lib.duffing_dobc_step(state, xs, r, 0.0 if k == 0 else H, params,
                                   ctypes.byref(u), ctypes.byref(w_hat))
        rows.append((t, u.value, w_hat.value, load(t), x[0], rc))
        if k == steps:
            break
        x = plant_step(x, u.value, t, H)
    return np.array(rows)


def ramp_error(rows: np.ndarray, lo: float, hi: float) -> tuple[float, float]:
    """min and max of the estimation error w - w_hat over [lo, hi]."""
    sel = (rows[:, 0] >= lo) & (rows[:, 0] <= hi)
    err = rows[sel, 3] - rows[sel, 2]
    return float(err.min()), float(err.max())


def exercise(unzipdir) -> dict:
    """Every other path of the FMI functions, with what each gave: FMU states (get, set,
    serialise) replay a step exactly; an input that is not finite, a state outside [domain],
    calls the FMU refuses, a wrong GUID, a reset.  One function of about 85 lines on purpose:
    it walks one instance through the FMI state machine in order, each step needing the last."""
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi1 import FMICallException

    md = read_model_description(unzipdir)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    out: dict = {}

    def slave(guid=md.guid):
        return FMU2Slave(guid=guid, unzipDirectory=str(unzipdir), instanceName="dobc",
                         modelIdentifier=md.coSimulation.modelIdentifier)

    def refused(call, *args) -> bool:
        try:
            call(*args)
        except FMICallException:
            return True
        return False

    cb = callbacks()
    try:
        slave("{00000000-0000-0000-0000-000000000000}").instantiate(callbacks=cb)
        out["wrong_guid"] = "instantiated"
    except Exception as exc:       # FMPy: "Failed to instantiate model"
        out["wrong_guid"] = str(exc)
    fmu = slave()
    fmu.instantiate(callbacks=cb)
    out["get_before_init"] = refused(fmu.getReal, [vr["u"]])
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([vr["x1"]], [0.01])
    out["u0"] = fmu.getReal([vr["u"], vr["w_hat"]])
    fmu.exitInitializationMode()
    t = 0.0

    def steps(n):
        nonlocal t
        rows = []
        for _ in range(n):
            fmu.doStep(t, H)
            t += H
            rows.append(tuple(fmu.getReal([vr["u"], vr["w_hat"]])))
        return rows

    steps(10)
    state = fmu.getFMUstate()
    t_saved, ahead = t, steps(5)
    fmu.setFMUstate(state)
    t = t_saved
    out["replay"] = steps(5) == ahead
    blob = fmu.serializeFMUstate(state)
    fmu.freeFMUstate(state)
    restored = fmu.deSerializeFMUstate(blob)
    fmu.setFMUstate(restored)
    fmu.freeFMUstate(restored)
    t = t_saved
    out["deserialized_replay"] = steps(5) == ahead
    held = fmu.getReal([vr["u"]])[0]
    fmu.setReal([vr["x2"]], [float("nan")])
    out["nan"] = (fmu.getInteger([vr["status"]])[0], fmu.getReal([vr["u"]])[0] == held,
                  fmu.doStep(t, H))
    t += H
    fmu.setReal([vr["x1"], vr["x2"]], [0.7, 0.0])
    out["outside"] = (fmu.getInteger([vr["status"]])[0],
                      fmu.getBoolean([vr["domain_warning"], vr["step_warning"]]))
    out["bad_vr"] = refused(fmu.getReal, [10_000])
    out["set_output"] = refused(fmu.setReal, [vr["u"]], [1.0])
    out["negative_step"] = refused(fmu.doStep, t, -H)
    fmu.reset()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    out["after_reset"] = fmu.getReal([vr["u"], vr["w_hat"], vr["p0"]])
    fmu.exitInitializationMode()
    fmu.terminate()
    out["after_terminate"] = refused(fmu.doStep, t, H)
    fmu.freeInstance()
    out["live_blocks"] = len(LIVE)
    return out


if __name__ == "__main__":      # the sanitizer run: FMU folder, C library
    fmu_rows = run_fmu(Path(sys.argv[1]), steps=600)
    c_rows = run_c(Path(sys.argv[2]), steps=600)
    print(float(np.max(np.abs(fmu_rows[:, 1:3] - c_rows[:, 1:3]))))
    print(exercise(Path(sys.argv[1])))
