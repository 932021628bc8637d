"""C code for the observer and the composite law: ``dobc-sym generate MODEL --target c``.

:func:`generate_files` renders ``templates/c/*.j2`` into ``NAME_dobc.h``, ``NAME_dobc.c`` and
``README.md`` (a dict, written atomically by the caller).  The generated C is C99, uses only
<math.h>, allocates nothing and has no globals.

Discretizations of ``NAME_observer_update``/``NAME_dobc_step``
(:data:`dobc_sym.design.discrete.DISCRETIZATIONS`):

* ``lowpass`` (the default): ŵ = a·ŵ_prev + (1 − a)·w̃, the model-inverse estimate w̃ from
  φ = L_f^(ρ−1)h, n and D = L_(f+g1u)φ at both samples, a = exp(−p0·n̄·dt); stable for every
  dt > 0.  The state keeps ŵ, φ, n and D (split in the input) at the previous sample, so a
  sample evaluates them at the new x only; (1 − a)/(n̄·dt) uses expm1 (p0 at dt = 0, where z
  is unchanged), and a and expm1(−q)/(−q) are kept in the state while −q = −p0·n̄·dt is the
  same as at the previous sample (:data:`.lowpass.POLE_BLOCK`: no libm call then, the same bits).  It equals ``observer_update(design, "lowpass")`` to rounding.
* ``euler`` and ``rk4`` on eq. (3), with the fused rate below.

Return values of the int functions: the errors ``NAME_EDT`` (−1: dt < 0, infinite or NaN),
``NAME_EINPUT`` (−2: x, r or u_prev not finite: checked before any work, or, for a value that
only sums, differences and products read, where the new values are, :func:`.flags.folded`) and
``NAME_ERANGE`` (−3: a new value not finite, checked after the work and before any store: the
new state is computed into locals and stored only when every value is finite; one test of the
values whose finiteness implies the others', :attr:`~dobc_sym.codegen.cprint.Block.finite`),
with which nothing changes;
else 0 or the warning bits ``NAME_WDOMAIN`` (1: x outside the [domain] box) and ``NAME_WSTEP``
(2: euler/rk4 with dt·|p0·n(x)| at or past the stability limit of the registry,
:mod:`dobc_sym.design.discrete`, at the samples the step used); the results are computed and stored all the same.

How the straight-line code is made (each public function is one block, CSE'd over all of its
outputs):

1. **Expression DAG.**  The derivation's sympy expressions (for large systems shared graphs built
   with ``_from_args``) are translated per block, iteratively and memoised by node identity,
   into a hash-consed DAG (:class:`dobc_sym.codegen.ir.Dag`): value numbering merges every equal subexpression,
   shared graph nodes stay shared, numeric coefficients are pulled out of products into linear
   combinations, and a sum and its negation are one node (``-c*x2 - f1*x1`` and
   ``c*x2 + f1*x1`` share).  Expressions affine in a symbol are split exactly
   (:meth:`~dobc_sym.codegen.ir.Dag.split`).
2. **Fusion.**  A sample's whole work is one block: the observer's step over the interval,
   p(x) (eq. 6), ŵ (eq. 3), u (eq. 8) and what the *next* interval needs, so sin/cos,
   divisions and L_f^(ρ−1)h are computed once per sample.  For euler and rk4 the state carries
   the observer's rate affine in z and u, ż = rate_z·z + rate_0 + rate_u·(u − s->u); ``dobc_step`` folds its own law
   u = α + β(z + p) into it, so z's recurrence is a single multiply-add and, for a matched
   disturbance, rate_z is exactly 0 (Theorem 3: l·g2 = l·g1·g0).
3. **Lowering** to binary operations (:mod:`dobc_sym.codegen.lower`): integer powers become multiplications (x³ → x·x·x, shared
   squares), a denominator used by several products becomes one reciprocal, half-integer powers
   use sqrt.  ``sympy.cse`` is tried as an extra pass on small (canonical) expressions and kept
   for a function only when it gives fewer operations.
4. **Printing** (:mod:`dobc_sym.codegen.cprint`): a node used once is printed inline, one used more often becomes a named
   ``const double`` temporary, in a deterministic order (byte-identical output on regeneration);
   the paper's quantities get their own names and a comment with the equation.

The package, for every shape: :mod:`.assembly` (the C names, the functions of one variant),
:mod:`.flags` (the return flags), :mod:`.steps` (the step strategies by (kind, shape), written
by kind in :mod:`.runge_kutta` and :mod:`.lowpass`), :mod:`.signatures` (the C function contract),
:mod:`.files` (the template context of both shapes, the (template, output) pairs, the
rendering), :mod:`.config` (:class:`CConfig`).
"""
from __future__ import annotations

from ... import __version__
from ...cnames import C_KEYWORDS, MATH_H, RESERVED, c_field_name, c_identifiers
from ...codegen.cprint import Block, Named, Output, c_number, emit
from ...codegen.ir import Dag
from ...codegen.lower import count_ops
from ...design import discrete
from ...errors import CodegenError
from .assembly import FIXED_NAMES
from .flags import domain_box
from .config import CConfig
from .files import RETURN_CODES, context, render, template_env
from .signatures import FunctionSpec, Param, function_specs

#: how the int functions advance the observer between samples (the registry's); the first is
#: the default
DISCRETIZATIONS = discrete.CHOICES
DEFAULT_DISCRETIZATION = discrete.DEFAULT



def generate_files(design, discretization: str = DEFAULT_DISCRETIZATION, *,
                   version: str | None = None, config: CConfig | None = None) -> dict[str, str]:
    """The C target: ``{NAME_dobc.h, NAME_dobc.c, README.md}`` as text, for ``design``.

    ``discretization`` is how :c:func:`NAME_observer_update` advances the observer between two
    samples (:data:`dobc_sym.design.discrete.DISCRETIZATIONS`): ``"lowpass"`` (the default: the
    model-inverse estimate low-passed with the exact pole exp(−p0·n̄·dt), stable for every
    dt > 0), ``"euler"`` (the previous sample's rate; stable for dt·|p0·n| < 2) or ``"rk4"`` (x
    interpolated linearly between the samples, the input held; dt·|p0·n| < 2.785).  ``config``
    gives every option at once (its discretization then wins).  The int functions return 0,
    ``NAME_EDT`` for a bad dt, or the warning bits ``NAME_WDOMAIN`` (x outside [domain]) and
    ``NAME_WSTEP`` (euler/rk4 past the stability limit).  Deterministic: the same design and
    options give byte-identical files.  Nothing is written here.  An unknown discretization is
    a CodegenError without a field (the caller says where the name came from).
    """
    if config is None:
        config = CConfig(discretization=discretization)
    config.method  # an unknown discretization fails here, before any work
    version = __version__ if version is None else version
    if design.exosystem is not None:               # #22: the exosystem observer's own C
        from .exo_files import generate
        return generate(design, config, version)
    return render(context(design, config, version))


#: the backend protocol's entry point (:mod:`dobc_sym.backends.base`)
files = generate_files


__all__ = ["C_KEYWORDS", "CConfig", "DEFAULT_DISCRETIZATION",
           "DISCRETIZATIONS", "FIXED_NAMES", "FunctionSpec", "MATH_H", "Param", "RETURN_CODES",
           "RESERVED", "Block", "Dag", "Named", "Output", "c_field_name",
           "c_identifiers", "c_number", "count_ops", "domain_box", "emit", "files", "function_specs", "generate_files",
           "template_env"]
