"""Models written with sympy.physics.mechanics (#20 item 11).

Two things, both on the way into :class:`~dobc_sym.model.system.ControlAffineSystem`:

* :func:`plain_fields`: ``dynamicsymbols`` (functions of time, ``q1(t)``) and their first
  derivatives wherever a system's arguments hold them become plain real symbols of the same
  name, ``q1(t) -> q1`` and ``Derivative(q1(t), t) -> q1d`` (sympy's own documentation names
  q1' ``q1d``), so a state made with ``dynamicsymbols`` is accepted like a Symbol.
* :func:`from_mechanics`: a ``KanesMethod`` or ``LagrangesMethod`` whose equations are formed,
  in mass-matrix form  K(q) q' = k(q, u)  (the kinematics),  M(x) u' = F(x, inputs, w),  as the
  plant x = (q, u), x' = f + g1·inputs + g2·w with
  f = (K⁻¹k, M⁻¹F(x, 0, 0)), g1 = (0, M⁻¹ ∂F/∂inputs), g2 = (0, M⁻¹ ∂F/∂w).
  The forcing must be affine in the inputs and disturbances, exactly (its Jacobian with respect
  to them free of them); anything else is a ModelError naming the entry.

sympy.physics.mechanics itself is never imported here: the methods are read through their
public attributes (``q``, ``u``, ``mass_matrix_full``, ``forcing_full``).
"""
from __future__ import annotations

import dataclasses
from types import MappingProxyType
from typing import Any, Mapping

import sympy as sp
from sympy.core.function import AppliedUndef

from ..errors import ModelError
from .keys import from_file

#: the ControlAffineSystem arguments that may hold sympy objects
FIELDS = ("states", "f", "g1", "g2", "h", "input", "disturbance", "inputs", "disturbances",
          "parameters", "p0", "nominal", "domain", "references", "alpha", "poles",
          "coefficients", "equilibrium", "definitions")


def _is_time_function(e: Any) -> bool:
    """q(t): an undefined function applied to one symbol (dynamicsymbols' form)."""
    return isinstance(e, AppliedUndef) and len(e.args) == 1 and isinstance(e.args[0], sp.Symbol)


def _is_rate(e: Any) -> bool:
    """q'(t): the first derivative of a time function with respect to its own argument."""
    return (isinstance(e, sp.Derivative) and _is_time_function(e.expr)
            and e.variable_count == ((e.expr.args[0], 1),))


def plain_name(e: Any) -> str:
    """The name of the plain symbol standing for q(t) (``q``) or q'(t) (``qd``)."""
    return f"{e.expr.func.__name__}d" if _is_rate(e) else e.func.__name__


def _atoms(value: Any, found: dict) -> None:
    """Collect the time functions and their rates in ``value`` (nested containers too), each
    shared subexpression visited once (linear in the expression graph, not its tree)."""
    stack, seen = [value], set()
    while stack:
        item = stack.pop()
        if isinstance(item, sp.MatrixBase):
            stack.extend(item)
        elif isinstance(item, sp.Basic):
            if item in seen:
                continue
            seen.add(item)
            if _is_rate(item) or _is_time_function(item):
                found.setdefault(item, None)
            else:
                stack.extend(item.args)
        elif isinstance(item, Mapping):
            stack.extend((*item.keys(), *item.values()))
        elif isinstance(item, (list, tuple)):
            stack.extend(item)


def plain_symbols(objects) -> dict:
    """Each time function or rate in ``objects`` -> a real Symbol of its :func:`plain_name`;
    two objects that would get one name (``qd(t)`` and ``q'(t)``) are a ModelError."""
    out, named = {}, {}
    for e in objects:
        name = plain_name(e)
        if name in named and named[name] != e:
            raise ModelError(f"{named[name]} and {e} would both be named {name!r}: rename one")
        named[name] = e
        out[e] = sp.Symbol(name, real=True)
    return out


def replaced(value: Any, mapping: dict) -> Any:
    """``value`` with ``mapping`` applied to every sympy object in it, containers kept."""
    if isinstance(value, sp.MatrixBase):
        return value.xreplace(mapping)
    if isinstance(value, sp.Basic):
        return value.xreplace(mapping)
    if isinstance(value, Mapping):
        return {replaced(k, mapping): replaced(v, mapping) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(replaced(v, mapping) for v in value)
    return value


def plain_fields(system) -> dict:
    """The arguments of ``system`` that hold time functions, each with them replaced by plain
    symbols (:func:`plain_symbols`); empty when there are none (nothing else is touched)."""
    if from_file():                   # a model file's parser makes plain symbols only
        return {}
    found: dict = {}
    _atoms([getattr(system, key) for key in FIELDS], found)
    if not found:
        return {}
    mapping = plain_symbols(sorted(found, key=sp.default_sort_key))
    out = {}
    for key in FIELDS:
        value = getattr(system, key)
        if isinstance(value, MappingProxyType):
            value = dict(value)
        new = replaced(value, mapping)
        if new is not value:
            out[key] = new
    return out


# -- KanesMethod / LagrangesMethod

def _equations(method) -> tuple[sp.Matrix, sp.Matrix, list, list]:
    """The method's full mass matrix and forcing, its coordinates and speeds."""
    try:
        q, u = list(method.q), list(method.u)
        mass, forcing = sp.Matrix(method.mass_matrix_full), sp.Matrix(method.forcing_full)
    except AttributeError:
        raise ModelError(f"expected a KanesMethod or LagrangesMethod, not "
                         f"{type(method).__name__}") from None
    except ValueError as exc:            # sympy: "Need to compute the equations of motion first"
        raise ModelError(f"form the equations of motion first (kanes_equations() or "
                         f"form_lagranges_equations()): {exc}") from None
    n, o = len(q), len(u)
    if getattr(method, "coneqs", None) or getattr(method, "_udep", None) or \
            getattr(method, "_qdep", None) or mass.shape != (n + o, n + o):
        raise ModelError("constrained systems (Lagrange multipliers, dependent coordinates or "
                         "speeds) are not supported: give the independent coordinates only")
    if any(not e.is_zero for e in (*mass[:n, n:], *mass[n:, :n])):
        raise ModelError("the mass matrix couples the kinematic and the dynamic equations")
    return mass, forcing, q, u


def _signals(given, pool: dict, what: str) -> tuple:
    """The inputs (or disturbances) by name: strings, Symbols or dynamicsymbols."""
    if isinstance(given, (str, sp.Basic)):
        given = [given]
    out = []
    for g in given:
        if isinstance(g, str):
            name = g
        elif _is_time_function(g) or _is_rate(g):
            name = plain_name(g)
        else:
            name = getattr(g, "name", None)
        if name not in pool:
            raise ModelError(f"the {what} {name!r} does not appear in the forcing (it has: "
                             f"{', '.join(sorted(pool)) or 'no symbols'})")
        out.append(pool[name])
    return tuple(out)


def _coefficients(F: sp.Matrix, signals: tuple, every: set, what: str) -> sp.Matrix:
    """∂F/∂signals, checked free of ``every`` input and disturbance: with both Jacobians so
    checked, F is affine in the inputs and disturbances, exactly."""
    J = F.jacobian(sp.Matrix(signals)) if signals else sp.zeros(F.rows, 0)
    for i in range(J.rows):
        for j in range(J.cols):
            if J[i, j].free_symbols & every and sp.simplify(J[i, j]).free_symbols & every:
                raise ModelError(f"the forcing is not affine in the {what}: its row {i + 1} "
                                 f"has d/d{signals[j]} = {J[i, j]}, which depends on them")
    return J


def _inverse(M: sp.Matrix) -> sp.Matrix:
    """M⁻¹ as adj(M)/det(M) (the identity kept as it is)."""
    if M == sp.eye(M.rows):
        return M
    det = M.det(method="berkowitz")
    if det.is_zero:
        raise ModelError("the mass matrix is singular")
    return M.adjugate() / det


def mechanics_fields(method, inputs, disturbances, h=None) -> dict:
    """The ControlAffineSystem arguments (states, f, g1, g2, h, inputs, disturbances) of a
    formed KanesMethod or LagrangesMethod (module docstring)."""
    mass, forcing, q, u = _equations(method)
    n = len(q)
    kin = getattr(method, "kindiffdict", None)
    if kin is not None:                  # Kane: any q' left in the forcing -> its speeds
        try:
            forcing = forcing.xreplace(kin())
        except AttributeError:
            pass
    found: dict = {}
    _atoms([mass, forcing, *q, *u], found)
    mapping = plain_symbols(sorted(found, key=sp.default_sort_key))
    mass, forcing = mass.xreplace(mapping), forcing.xreplace(mapping)
    states = [mapping[s] for s in (*q, *u)]
    pool = {s.name: s for s in forcing.free_symbols if isinstance(s, sp.Symbol)}
    us = _signals(inputs, pool, "input")
    ws = _signals(disturbances, pool, "disturbance")
    signals = set(us) | set(ws)
    if (mass.free_symbols | forcing[:n, :].free_symbols) & signals:
        raise ModelError("the inputs and disturbances must enter the forcing only (not the mass "
                         "matrix or the kinematic equations)")
    F = forcing[n:, :]
    B = _coefficients(F, us, signals, "inputs")
    E = _coefficients(F, ws, signals, "disturbances")
    F0 = F.xreplace({s: 0 for s in signals})
    Minv = _inverse(mass[n:, n:])
    top = _inverse(mass[:n, :n]) * forcing[:n, :]
    zeros = [[0] * len(us) for _ in range(n)], [[0] * len(ws) for _ in range(n)]
    out_h = list(states[:n]) if h is None else h
    return {
        "states": states,
        "f": [*top, *(Minv * F0)],
        "g1": zeros[0] + (Minv * B).tolist(),
        "g2": zeros[1] + (Minv * E).tolist(),
        "h": out_h,
        "inputs": list(us),
        "disturbances": list(ws),
    }


def _check_options(cls, options) -> None:
    """A one-line ModelError naming an option ``cls`` does not take (not a raw TypeError from
    the constructor)."""
    known = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(options) - known)
    if unknown:
        raise ModelError(f"from_mechanics: {unknown[0]!r} is not an argument of "
                         f"{cls.__name__} (its arguments: {', '.join(sorted(known))})")


def from_mechanics(cls, method, inputs, disturbances, *, h=None, **options):
    """``cls`` (ControlAffineSystem) from a KanesMethod or LagrangesMethod: see the module
    docstring; ``options`` are the other ControlAffineSystem arguments (parameters, p0, domain,
    controller, ...), where dynamicsymbols are accepted as everywhere."""
    _check_options(cls, options)
    fields = mechanics_fields(method, inputs, disturbances, h)
    given = sorted(set(options) & {*fields, "input", "disturbance"})
    if given:
        raise ModelError(f"from_mechanics derives {', '.join(given)} from the method: do not "
                         "give them")
    return cls(**fields, **options)
