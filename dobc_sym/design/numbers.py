"""One rule for the numbers a design hands to the backends (issue 20, item 7).

Every number the design produces that the generated code prints or computes with — p0 (P0's
entries), n0 and n_max, λ0 and ν, the step limits of the discretizations, the error bound — must
be a finite, *normal* double (zero only where zero is a legitimate value, as an entry of P0), so
that the backends never meet an overflow, an underflow to a subnormal or a division by zero.
The consequences are computed exactly (sympy) before they are tested, so that 1/p0 or ν² can not
overflow silently on the way.  A number that breaks the rule is a one-line DerivationError at
derive, naming the field and the value — the same rule the model file's constants obey.
"""
from __future__ import annotations

import sys

import sympy as sp

from ..errors import DerivationError
from ..symbolic.lie import exact_parameter_values
from .discrete import DISCRETIZATIONS

#: the smallest positive normal double, 2.2250738585072014e-308
SMALLEST = sys.float_info.min
#: the largest finite double, 1.7976931348623157e308
LARGEST = sys.float_info.max


def _shown(value) -> str:
    """``value`` in a message: a few digits, whatever its size (sympy's printing never
    overflows)."""
    try:
        return sp.sstr(sp.N(value, 4))
    except (TypeError, ValueError, ArithmeticError):
        return str(value)[:40]


def require_double(field: str, value, *, zero: bool = False, why: str = "") -> None:
    """A DerivationError unless ``value`` (a real sympy number or a float) is a finite, normal
    double: SMALLEST <= |value| <= LARGEST (exactly zero is accepted when ``zero``).  ``why``
    says how the value was obtained, for the message."""
    v = value if isinstance(value, sp.Basic) else (
        sp.Integer(value) if isinstance(value, int) else sp.Float(value))   # never a string
    if v.is_zero and zero:
        return
    ok = bool(v.is_number and v.is_real and v.is_finite)
    if ok:
        magnitude = abs(v)
        ok = bool(magnitude >= SMALLEST) and bool(magnitude <= LARGEST)
    if not ok:
        how = f" ({why})" if why else ""
        raise DerivationError(
            f"{field} = {_shown(v)}{how} is not a normal double (the generated code needs a "
            f"finite number between {SMALLEST:.4g} and {LARGEST:.4g} in magnitude): "
            "check the observer's p0 or P0, bandwidth, disturbance_rate and error_bound and the "
            "model's scale")


def check_scalar(design) -> None:
    """The rule on a scalar design: p0, n0, n_max, the fastest rate |p0|·n_max, each step limit
    c/(|p0|·n_max) and wd/(p0 n0)."""
    for field in ("p0", "n0", "n_max"):
        require_double(field, getattr(design, field))
    require_double("|p0| n_max", abs(design.p0) * design.n_max,
                   why="the fastest rate of the observer error")
    _limits_and_bound(design, lambda method: f"{method.step_limit}/(|p0| n_max)",
                      "wd/(p0 n0), eq. 7")


def check_gain(P0, system, why: str = "") -> None:
    """Each entry of a vector gain P0, at the model's parameter values, is zero or a normal
    double (``why``: how P0 was obtained, for the message)."""
    values = exact_parameter_values(system)
    for k, e in enumerate(P0):
        require_double(f"P0[{k // P0.cols}][{k % P0.cols}]", e.xreplace(values), zero=True,
                       why=why)


def check_vector(design) -> None:
    """The rule on a vector design: P0's entries, λ0, ν, ν², each step limit r·2λ0/ν² and
    wd/λ0."""
    check_gain(design.p0, design.system)
    lam0, nu = design.lambda0, design.rate_max
    require_double("lambda0", lam0, why="the certified rate of P0·D(x)")
    require_double("nu", nu, why="the bound of max ‖P0·D(x)‖₂")
    require_double("nu²", nu ** 2, why="in the step limit 2·lambda0/nu²")
    _limits_and_bound(design, lambda method: f"{method.disc_radius}·2·lambda0/nu²", "wd/lambda0")


def _limits_and_bound(design, rule, bound: str) -> None:
    """Each finite step limit of the registry (:meth:`~.discrete.Discretization.dt_limit`) and
    the error bound are normal doubles; ``rule(method)`` and ``bound`` say how they are
    computed, for the message."""
    for method in DISCRETIZATIONS.values():
        limit = method.dt_limit(design)
        if limit is not None:
            require_double(f"the {method.name} step limit", limit, why=rule(method))
    if design.estimation_error_bound is not None:
        require_double("estimation_error_bound", design.estimation_error_bound, why=bound)


def check_design(design) -> None:
    """The rule on every number of ``design`` the backends use (its gain's rule)."""
    design.gain.check(design)
