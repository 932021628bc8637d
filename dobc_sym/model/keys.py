"""The tables and keys of a model file, in the order files are written (read by model/toml.py,
written by model/write.py), and the Python arguments that carry them (for the API's errors)."""
from __future__ import annotations

import contextlib
import contextvars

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
