"""The FMU of an exosystem observer (#22 item 4): ``generate --target fmu`` wraps the exosystem
C (dobc_sym.backends.c.exo) as it wraps today's C, with ŵ and ξ̂ = (xi_hat_1 ... xi_hat_S) as
outputs.  Checked with FMPy: the model description validates for every discretization, scalar
and vector; co-simulated, the FMU gives the generated C's outputs (driven through ctypes the same
way) and estimates w = 10 sin 2t on duffing_harmonic.

duffing_harmonic (tests/test_exosystem_design.py): ω = 2, poles −5, −5, K = [10, 21/2], n = 1;
the continuous observer's error on w = 10 sin 2t is 20 t e^{−5t} (1.8e-5 at t = 3 s), and the
sampled low-pass adds a residual O(ω dt) of the amplitude: ~2e-2 at dt = 1e-3, below 1e-2·10.
"""
from __future__ import annotations

import ctypes
import re
import subprocess
import tomllib
import zipfile

import numpy as np
import pytest

import dobc_sym
from conftest import EXAMPLES
from dobc_sym.backends import fmu as fmu_target
from dobc_sym.backends.c import DISCRETIZATIONS
from dobc_sym.backends.fmu.variables import variables
from dobc_sym.design.signals import signals
from dobc_sym.model.toml import model_from_dict
from support.compilers import CC, GCC, STRICT

fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402
from support.fmu_cosim import started  # noqa: E402

HARMONIC = EXAMPLES / "duffing_harmonic.toml"
#: the plant of duffing_harmonic.toml: m, c, f1, f3, kt
M, C, F1, F3, KT = 1.0, 5.0, 100.0, 500000.0, 1.0


def _binary_or_skip():
    if fmu_target.build.missing() is not None or CC is None:
        pytest.skip(f"no binary can be built here: {fmu_target.build.missing() or 'no cc'}")


def _vector_design():
    """arm2_computed_torque with d1 harmonic at 2 rad/s (as tests/test_exosystem_c.py): S = 3
    (d1's two modes, d2's constant), q = 2, m = 2."""
    text = (EXAMPLES / "arm2_computed_torque.toml").read_text().replace(
        "P0 = [[20.0, 0.0], [0.0, 20.0]]", "bandwidth = 5.0")
    text = re.sub(r"q2 = \[[^\]]*\]", "q2 = [-0.5, 0.5]", text)
    text += '\n[disturbance_model.d1]\nkind = "harmonic"\nfrequencies = [2.0]\nconstant = false\n'
    return dobc_sym.derive(model_from_dict(tomllib.loads(text), source="v", default_name="v"))


@pytest.fixture(scope="module")
def harmonic():
    return dobc_sym.derive(dobc_sym.load_model(HARMONIC))


@pytest.fixture(scope="module")
def vector():
    return _vector_design()


def _unzip(design, folder, **options):
    data = dobc_sym.generate(design, "fmu", **options)[f"{design.system.name}.fmu"]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "model.fmu").write_bytes(data)
    with zipfile.ZipFile(folder / "model.fmu") as zf:
        zf.extractall(folder / "x")
    return folder / "model.fmu", folder / "x"


def _library(design, folder):
    """The generated C (the same discretization as the FMU's default) as a shared library."""
    name = design.system.name
    dobc_sym.generate(design, "c", out=folder)
    lib = folder / f"lib{name}.so"
    subprocess.run([CC, "-std=c99", "-O2", "-fPIC", "-shared", str(folder / f"{name}_dobc.c"),
                    "-o", str(lib), "-lm"], check=True)
    return lib


def _outputs(design) -> list[str]:
    """The FMU's outputs in order: the inputs, the estimates, ξ̂'s entries."""
    return [v.name for v in variables(design) if v.causality == "output"
            and v.type == "Real"]


class _Fmu:
    """The FMU as the controller: at each sample the state and references set, the outputs read
    (direct feedthrough), then fmi2DoStep over ``h``."""

    def __init__(self, unzip, design, h: float):
        self.fmu, self.vr = started(unzip)
        self.h, self.t = h, 0.0
        system = design.system
        others = system.references if design.control is not None else system.inputs
        self.inputs = [self.vr[s.name] for s in (*system.states, *others)]
        self.outs = [self.vr[n] for n in _outputs(design)]

    def __call__(self, x, r) -> np.ndarray:
        """The outputs at the state ``x`` and the references ``r`` (without a controller: the
        input applied from this sample on)."""
        self.fmu.setReal(self.inputs, [*x, *r])
        out = np.array(self.fmu.getReal(self.outs))
        self.fmu.doStep(self.t, self.h)
        self.t += self.h
        return out


class _C:
    """The generated C as the controller: NAME_init at the first sample, then NAME_dobc_step
    with dt = 0 there and ``h`` after; (u, w_hat, xi_hat) as the FMU orders them."""

    def __init__(self, lib_path, design, h: float):
        self.name, self.h, self.k = design.system.name, h, 0
        self.lib = ctypes.CDLL(str(lib_path))
        n_par = len(design.param_symbols)
        sig = signals(design)
        self.m, self.q, self.S = sig.m, sig.q, sig.nz
        self.p = (ctypes.c_double * n_par)()
        getattr(self.lib, f"{self.name}_params_default")(self.p)
        self.state = ctypes.create_string_buffer(4096)     # larger than NAME_state
        step = getattr(self.lib, f"{self.name}_dobc_step")
        step.argtypes = [ctypes.c_void_p] * 3 + [ctypes.c_double] + [ctypes.c_void_p] * 4
        self.step = step

    def __call__(self, x, r) -> np.ndarray:
        xs, rs = (ctypes.c_double * len(x))(*x), (ctypes.c_double * max(len(r), 1))(*r)
        if self.k == 0:
            getattr(self.lib, f"{self.name}_init")(self.state, xs, self.p)
        u, w = (ctypes.c_double * self.m)(), (ctypes.c_double * self.q)()
        xi = (ctypes.c_double * self.S)()
        rc = self.step(self.state, xs, rs, 0.0 if self.k == 0 else self.h, self.p, u, w, xi)
        assert rc >= 0
        self.k += 1
        return np.array([*u, *w, *xi])


def _duffing_rate(x, u, t):
    w = 10.0 * np.sin(2.0 * t)
    return np.array([x[1], (-C * x[1] - F1 * x[0] - F3 * x[0] ** 3 + KT * u + w) / M])


def _closed_loop(controller, h: float, steps: int, law: bool = True) -> np.ndarray:
    """Rows (t, outputs) of duffing_harmonic under w = 10 sin 2t: the plant by one RK4 step per
    sample with u held, u the controller's first output at yd = 0 (``law``) or u = 0."""
    x, rows = np.zeros(2), []
    for k in range(steps + 1):
        t = k * h
        out = controller(x, [0.0])
        rows.append((t, *out))
        u = out[0] if law else 0.0
        k1 = _duffing_rate(x, u, t)
        k2 = _duffing_rate(x + h / 2 * k1, u, t + h / 2)
        k3 = _duffing_rate(x + h / 2 * k2, u, t + h / 2)
        k4 = _duffing_rate(x + h * k3, u, t + h)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(rows)


# ------------------------------------------------------------------ the model description

@pytest.mark.parametrize("method", DISCRETIZATIONS)
def test_every_discretization_validates(harmonic, vector, method, tmp_path):
    for design in (harmonic, vector):
        fmu, _ = _unzip(design, tmp_path / design.system.name, discretization=method,
                        source_only=True)
        assert validate_fmu(str(fmu)) == []


@pytest.mark.skipif(GCC is None, reason="gcc is not installed")
@pytest.mark.parametrize("method", DISCRETIZATIONS)
def test_the_wrappers_compile_with_strict_flags(harmonic, vector, method, tmp_path):
    # the wrapper and the exosystem C together, under the tests' strict flags (-Werror)
    headers = fmu_target.build.fmi_headers()
    for design in (harmonic, vector):
        name = design.system.name
        _, unzip = _unzip(design, tmp_path / name, discretization=method, source_only=True)
        src = unzip / "sources"
        res = subprocess.run([GCC, *STRICT, "-O2", "-I", str(headers), "-I", str(src), "-c",
                              str(src / f"{name}_fmi2.c"), "-o", str(tmp_path / "w.o")],
                             capture_output=True, text=True)
        assert res.returncode == 0, res.stderr


def test_the_outputs_are_u_w_hat_and_xi_hat(harmonic, vector):
    # scalar: S = 2 (the sine and cosine of the 2 rad/s mode); vector: d1 harmonic (2 states)
    # and d2 a constant (1): S = 3, the inputs tau1, tau2, the estimates d1_hat, d2_hat
    assert _outputs(harmonic) == ["u", "w_hat", "xi_hat_1", "xi_hat_2"]
    assert _outputs(vector) == ["tau1", "tau2", "d1_hat", "d2_hat", "xi_hat_1", "xi_hat_2",
                                "xi_hat_3"]


def test_the_estimates_description_is_c_xi_hat(harmonic, vector):
    # an exosystem observer's estimate is w_hat = C xi_hat, not eq. (3)'s z + p
    def text(design, name):
        (v,) = [v for v in variables(design) if v.name == name]
        return v.description
    assert "(w_hat = C xi_hat)" in text(harmonic, "w_hat")
    assert "eq. 3" not in text(harmonic, "w_hat")
    assert "(w_hat[1] = (C xi_hat)[1])" in text(vector, "d2_hat")


def test_xi_names_stay_off_the_model(tmp_path):
    # a parameter named xi_hat_1 keeps its name; the FMU's output becomes xi_hat_1_
    text = HARMONIC.read_text().replace("k0", "xi_hat_1")
    d = dobc_sym.derive(model_from_dict(tomllib.loads(text), source="n", default_name="n"))
    assert _outputs(d) == ["u", "w_hat", "xi_hat_1_", "xi_hat_2"]
    names = [v.name for v in variables(d) if v.causality == "parameter"]
    assert "xi_hat_1" in names
    fmu, _ = _unzip(d, tmp_path, source_only=True)
    assert validate_fmu(str(fmu)) == []


# ------------------------------------------------------------------ co-simulation

def test_cosimulation_equals_the_c_and_converges(harmonic, tmp_path):
    _binary_or_skip()
    h, steps = 1e-3, 4000
    fmu, unzip = _unzip(harmonic, tmp_path / "fmu")
    assert validate_fmu(str(fmu)) == []
    rows = _closed_loop(_Fmu(unzip, harmonic, h), h, steps)
    c_rows = _closed_loop(_C(_library(harmonic, tmp_path / "c"), harmonic, h), h, steps)
    assert np.max(np.abs(rows[:, 1:] - c_rows[:, 1:])) <= 1e-9        # u, w_hat, xi_hat
    assert rows[0, 2] == 0.0 and not rows[0, 3:].any()                 # xi_hat(0) = 0
    # w_hat = C xi_hat = xi_hat_1 (C = [1, 0])
    assert np.array_equal(rows[:, 2], rows[:, 3])
    late = rows[:, 0] >= 3.0
    w = 10.0 * np.sin(2.0 * rows[late, 0])
    assert np.max(np.abs(w - rows[late, 2])) < 1e-2 * 10.0
    # xi_2 = (dw/dt)/2 = 10 cos 2t: the second entry converges the same way
    assert np.max(np.abs(10.0 * np.cos(2.0 * rows[late, 0]) - rows[late, 4])) < 1e-2 * 10.0


def test_vector_fmu_equals_the_c(vector, tmp_path):
    # no plant: the arm's states follow a given path inside the domain (q2 in [-0.5, 0.5]) and
    # both controllers see the same samples; u, d1_hat, d2_hat and xi_hat agree
    _binary_or_skip()
    h, steps = 1e-2, 300
    fmu, unzip = _unzip(vector, tmp_path / "fmu")
    assert validate_fmu(str(fmu)) == []
    fmu_ctrl, c_ctrl = _Fmu(unzip, vector, h), _C(_library(vector, tmp_path / "c"), vector, h)
    gap = 0.0
    for k in range(steps + 1):
        t = k * h
        x = [0.5 + 0.1 * np.sin(t), -0.3 + 0.1 * np.cos(t), 0.1 * np.cos(t), -0.1 * np.sin(t)]
        a, b = fmu_ctrl(x, [0.5, -0.3]), c_ctrl(x, [0.5, -0.3])
        gap = max(gap, float(np.max(np.abs(a - b) / (1.0 + np.abs(b)))))
    assert gap <= 1e-9
    md = read_model_description(str(unzip))
    assert [v.name for v in md.modelVariables if v.causality == "output"][:7] == \
        _outputs(vector)


def test_observer_fmu_without_a_controller(tmp_path):
    # duffing_harmonic without [controller]: u is an input (held over the step), the outputs
    # w_hat, xi_hat_1, xi_hat_2; the open plant under w = 10 sin 2t stays in the domain, and
    # the estimate converges as with the controller (the error does not depend on u)
    _binary_or_skip()
    text = HARMONIC.read_text()
    text = text.split("[controller]")[0] + "[simulation]" + text.split("[simulation]")[1]
    d = dobc_sym.derive(model_from_dict(tomllib.loads(text.replace(
        'references = { yd = "0" }\n', "")), source="o", default_name="o"))
    assert _outputs(d) == ["w_hat", "xi_hat_1", "xi_hat_2"]
    fmu, unzip = _unzip(d, tmp_path)
    assert validate_fmu(str(fmu)) == []
    h = 1e-3
    rows = _closed_loop(_Fmu(unzip, d, h), h, 4000, law=False)
    late = rows[:, 0] >= 3.0
    assert np.max(np.abs(10.0 * np.sin(2.0 * rows[late, 0]) - rows[late, 1])) < 1e-2 * 10.0
    assert np.array_equal(rows[:, 1], rows[:, 2])                      # w_hat = xi_hat_1


@pytest.mark.skipif(GCC is None, reason="gcc is not installed")
def test_a_model_without_parameters_builds_an_fmu(tmp_path):
    """Audit finding 4: `generate nop.toml --target fmu` (no [parameters], an exact gain: no
    tunable parameter at all) stopped with "ValueError: max() arg is an empty sequence"; now
    the FMU builds, validates, has no parameter variable, and its wrapper compiles strictly."""
    from test_exosystem_c import NO_PARAMETERS
    _binary_or_skip()
    d = dobc_sym.derive(model_from_dict(tomllib.loads(NO_PARAMETERS), source="n",
                                        default_name="n"))
    fmu, unzip = _unzip(d, tmp_path)
    assert validate_fmu(str(fmu)) == []
    assert not [v for v in read_model_description(str(fmu)).modelVariables
                if v.causality == "parameter"]
    src = unzip / "sources"
    res = subprocess.run([GCC, *STRICT, "-O2", "-I", str(fmu_target.build.fmi_headers()),
                          "-I", str(src), "-c", str(src / "nop_fmi2.c"), "-o",
                          str(tmp_path / "w.o")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
