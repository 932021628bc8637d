"""The tables and keys of a model file, in the order files are written (read by model/toml.py,
written by model/write.py), and the Python arguments that carry them (for the API's errors)."""
from __future__ import annotations

import contextlib
import contextvars

from ..errors import ModelError

#: the keys of [observer], in the order files write them
OBSERVER_KEYS = ("p0", "bandwidth", "nominal", "disturbance_rate", "error_bound")
#: the keys of [observer] for an exosystem observer (#22): the Python arguments that carry them
EXO_OBSERVER_KEYS = {"poles": "observer_poles", "K": "observer_gain"}
TOP_KEYS = ("name", "states", "input", "disturbance", "inputs", "disturbances", "parameters",
            "definitions", "dynamics", "observer", "domain", "controller", "simulation",
            "disturbance_model")


#: set while a model file is being read: errors then name the file's tables and keys
_FROM_FILE = contextvars.ContextVar("dobc_sym_from_file", default=False)

#: a model file's field -> the ControlAffineSystem argument that carries it
_ARGUMENTS = {
    "name": "name", "states": "states", "input": "input", "disturbance": "disturbance",
    "definitions": "definitions", "dynamics.f": "f", "dynamics.g1": "g1",
    "dynamics.g2": "g2", "dynamics.h": "h", "domain": "domain",
    "observer": "p0=, bandwidth=, disturbance_rate=, error_bound",
    "observer.p0": "p0", "observer.bandwidth": "bandwidth", "observer.nominal": "nominal",
    "observer.error_bound": "error_bound", "observer.poles": "observer_poles",
    "observer.K": "observer_gain", "disturbance_model": "disturbance_model",
    "controller": "alpha=, controller_kind=, poles=, coefficients=, references",
    "controller.alpha": "alpha", "controller.kind": "controller_kind",
    "controller.poles": "poles", "controller.coefficients": "coefficients",
    "controller.equilibrium": "equilibrium", "controller.references": "references",
    "controller.u_min": "u_min", "controller.u_max": "u_max",
}


def argument_of(field: str | None) -> str | None:
    """The Python argument for a model-file field: "dynamics.f[1]" -> "f[1]", "domain" ->
    "domain=" (the Python API's errors name what the caller wrote)."""
    if not field:
        return field
    for key in sorted(_ARGUMENTS, key=len, reverse=True):
        if field == key:
            return _ARGUMENTS[key] + "="
        if field.startswith(key + "["):
            return _ARGUMENTS[key] + field[len(key):]
    return field


def from_file() -> bool:
    """True while a model file is being read."""
    return _FROM_FILE.get()


@contextlib.contextmanager
def reading_file():
    """Inside, a system's errors name the model file's fields (used by the TOML reader)."""
    token = _FROM_FILE.set(True)
    try:
        yield
    finally:
        _FROM_FILE.reset(token)


#: every table and key of a model file and what it holds, in the order files write them: the
#: command's model-file help (``dobc-sym help model`` and each command's epilog) is generated
#: from it, so a key added here is documented there (#24 item 8)
MODEL_FILE = (
    ("`name`", (), "optional, default the file stem; a C identifier (it names generated code)"),
    ("`states`", (), "the state names, in order"),
    ("`input`, `disturbance`", (), "optional names of a scalar model's input and disturbance "
     "(default u and w)"),
    ("`inputs`, `disturbances`", (), "several inputs (m) and disturbances (q), the vector "
     "observer and controller: g1 and g2 are then n rows of m and q entries, h a list of q "
     "outputs, [observer] P0 a q×q matrix (or a number for that multiple of I)"),
    ("[parameters]", ("NAME = number", "NAME = { value, range = [lower, upper] }"),
     "usable in every expression, kept as symbols in the formulas; a range makes the "
     "parameter uncertain (the true plant may differ from the value the design uses: "
     "`dobc-sym robust`)"),
    ("[definitions]", ("NAME = expression",), "optional named subexpressions, read in order, "
     "each standing for its expression in every later field"),
    ("[dynamics]", ("f", "g1", "g2", "h"), "x' = f + g1 u + g2 w, y = h: one expression per "
     "state (g1, g2 rows of m and q for a vector model), h one expression (q for a vector "
     "model)"),
    ("[observer]", ("p0", "P0", "bandwidth", "nominal", "disturbance_rate", "error_bound",
                    "poles", "K"),
     "the gain p0 (P0); or `bandwidth` lambda (1/s), the certified decay rate (a vector "
     "model's P0 = lambda·D(x̄)⁻¹ at `nominal`, default the domain's centre); or "
     "`disturbance_rate` wd with `error_bound` eps, chosen so that wd/rate <= eps; "
     "`disturbance_rate` with p0 or bandwidth gives the bound (7); `poles` or `K`: the gain "
     "of an exosystem observer"),
    ("[disturbance_model]", ("kind", "order", "frequencies", "constant", "A", "C"),
     "optional: what the observer assumes of w, `kind` = bounded_rate (default), polynomial "
     "(`order`), harmonic (`frequencies`, `constant`) or exosystem (`A`, `C`); one "
     "[disturbance_model.NAME] per disturbance of a vector model"),
    ("[domain]", ("STATE = [lower, upper]",), "optional box over which n0 (lambda0) and "
     "every certificate are proved"),
    ("[controller]", ("references", "alpha", "kind", "poles", "coefficients", "equilibrium",
                      "u_min", "u_max"),
     "optional: `references` (names; a tracking law's derivatives NAME_dot, NAME_ddot, ... "
     "where listed) and the baseline `alpha` (one per input); or `kind` = "
     "\"feedback_linearization\" with `poles` or `coefficients` (and `equilibrium`); "
     "`u_min`, `u_max`: actuator limits (one per input), applied by the simulation and the "
     "generated code, the observer fed the applied input"),
    ("[simulation]", ("t_final", "dt", "x0", "references", "disturbance", "rtol", "atol",
                      "noise", "seed", "compare", "ladrc", "plant"),
     "optional scenario of `simulate` (default 10 s from x0 = 0, every reference 0, no "
     "disturbance): end time, output step, start, `references` NAME = expression of t (a "
     "law's derivatives not listed are differentiated exactly), the integrator's "
     "tolerances, `noise` = { STATE = standard deviation } measurement noise held at the "
     "sample period (seeded by `seed`), `compare` = [\"baseline\", \"pid\", \"ladrc\"] the "
     "laws run beside the DOBC (`ladrc` its tuning), `plant` = { NAME = value } the true "
     "plant's parameters (each within its range; the design keeps the model's values)"),
    ("[simulation.disturbance]", ("t", "w (or the disturbance's name)", "expression",
                                  "noise_std", "noise_dt", "seed"),
     "w(t): a piecewise-linear table t = [...], w = [...] (held beyond its ends) or an "
     "expression of t; seeded Gaussian noise on it; a vector model names each disturbance "
     "(a list per t or an expression)"),
)


def check_keys(table, known, field: str | None = None, shown=lambda key: key) -> None:
    """Refuse the first key of ``table`` that is not ``known``, naming it as ``shown`` spells it
    (a model file shortens a long one) and listing the known keys."""
    for key in table:
        if key not in known:
            raise ModelError(f"unknown key {shown(key)!r} (known: {', '.join(known)})",
                             field=field)
