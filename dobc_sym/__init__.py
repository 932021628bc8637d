"""dobc-sym: nonlinear disturbance observers and DOBC laws derived from a symbolic plant.

The method is Chen & Guo (2004): for ẋ = f(x) + g1(x)u + g2(x)w, y = h(x), derive the relative
degree ρ from w to h, the observer ż = −l g2 (z + p) − l (f + g1 u), ŵ = z + p with
p = p0 L_f^(ρ−1)h and l = ∂p/∂x, and the composite law u = α(x) + β(x)ŵ.

    >>> import dobc_sym
    >>> design = dobc_sym.derive(dobc_sym.load_model("examples/duffing.toml"))
    >>> design.relative_degree
    2
"""
from __future__ import annotations

from .errors import CodegenError, DerivationError, DobcError, ModelError, OutputError
from .version import __version__


#: every other public name, imported on first use (PEP 562): a command imports only what it
#: needs (`dobc-sym derive` neither the backends' registry nor the output machinery, CasADi,
#: numpy or matplotlib), and `import dobc_sym` costs little beyond the errors
_LAZY = {
    "derive": ("dobc_sym.design.derivation", "derive"),
    "Derivation": ("dobc_sym.design.derivation", "Derivation"),
    "ControlAffineSystem": ("dobc_sym.model", "ControlAffineSystem"),
    "load_model": ("dobc_sym.model", "load_model"),
    "generate": ("dobc_sym.backends.base", "generate"),
    "to_casadi": ("dobc_sym.casadi_design", "to_casadi"),
    "simulate": ("dobc_sym.sim.continuous", "simulate"),
    "simulate_batch": ("dobc_sym.sim.batch", "simulate_batch"),
    "simulate_sampled": ("dobc_sym.sim.sampled", "simulate_sampled"),
    "SimulationWarning": ("dobc_sym.sim.measure", "SimulationWarning"),
    "DivergenceWarning": ("dobc_sym.sim.measure", "DivergenceWarning"),
    "DomainWarning": ("dobc_sym.sim.measure", "DomainWarning"),
    "EulerStepWarning": ("dobc_sym.sim.sampled", "EulerStepWarning"),
    "to_control": ("dobc_sym.interop", "to_control"),
    "load_design": ("dobc_sym.design.cache", "load_design"),
    "report": ("dobc_sym.reporting", "report"),
    "robust": ("dobc_sym.robustness", "robust"),
    "lumped_disturbance": ("dobc_sym.design.lumped", "lumped_disturbance"),
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'dobc_sym' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


def default_params(design: "Derivation") -> list[float]:
    """The parameter vector of ``design``: [parameters] values in file order, then p0."""
    return design.default_params()


__all__ = [
    "CodegenError", "ControlAffineSystem", "Derivation", "DerivationError", "DivergenceWarning",
    "DobcError", "DomainWarning", "EulerStepWarning", "ModelError", "OutputError",
    "SimulationWarning", "default_params", "derive", "generate", "load_design", "load_model",
    "lumped_disturbance", "report", "robust", "simulate", "simulate_batch", "simulate_sampled",
    "to_casadi", "to_control", "__version__",
]
