"""The sampled functions ``init``, ``observer_update`` and ``dobc_step``: one strategy per
(kind of discretization, shape) in :data:`BUILDERS` (:mod:`dobc_sym.design.discrete`), the
strategies of a kind in its module: :mod:`.runge_kutta` (euler, rk4, any explicit tableau; the
scalar folded-u recurrence, the vector rate with P0 kept outside) and :mod:`.lowpass` (the
scalar exact pole, the vector backward-Euler solve)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from ...design import discrete
from . import lowpass, runge_kutta
from .assembly import CFunction, is_vector


def sampled_functions(asm) -> dict[str, CFunction]:
    """init, observer_update and (with a controller) dobc_step of ``asm``'s discretization,
    by the builder of its (kind, shape) in :data:`BUILDERS`."""
    return BUILDERS[(asm.method.kind, is_vector(asm.design))].functions(asm)



@dataclass(frozen=True)
class Strategy:
    """The C of one (kind, shape): its sampled functions, the rows of NAME_state, and whether
    those rows (less :data:`.lowpass.POLE_CACHE`) are the registry's state of the method."""

    functions: Callable
    state: Callable
    registry_state: bool = True
    summary: str | None = None      # observer_update's line, where not the registry's



#: (kind of discretization, vector shape) -> its strategy (sampled functions, state): the one
#: table of the C step strategies (the scalar exact pole and folded-u recurrence, the vector
#: solve and P0 kept outside); a new kind needs one entry per shape here
BUILDERS = {
    (discrete.RUNGE_KUTTA, False): Strategy(runge_kutta.scalar_functions, runge_kutta.scalar_state),
    (discrete.LOWPASS, False): Strategy(lowpass.scalar_functions, lowpass.scalar_state),
    # the vector Runge-Kutta state keeps P0 outside the rate (drift_u, not rate_u: the input
    # enters when it is applied), no |p0 n| (its WSTEP test is a constant), no rate_z (z is
    # known at the sample), x only for stages inside the interval: not the registry's state
    (discrete.RUNGE_KUTTA, True): Strategy(runge_kutta.vector_functions,
                                           runge_kutta.vector_state, registry_state=False),
    (discrete.LOWPASS, True): Strategy(lowpass.vector_functions, lowpass.vector_state,
                                       summary=lowpass.VECTOR_SUMMARY),
}
