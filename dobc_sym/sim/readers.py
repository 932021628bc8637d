"""The readers of single [simulation] values (a positive number, a seed, the measurement noise
table), apart from the scenario they make (:mod:`.scenario`): untrusted data checked, never
evaluated."""
from __future__ import annotations

from typing import Any, Mapping

from ..errors import ModelError
from ..model.parse import number


def plain(value: Any) -> Any:
    """A numpy scalar or array as the Python number or list it holds (the API takes them)."""
    return value.tolist() if hasattr(value, "tolist") and hasattr(value, "dtype") else value


def positive(value: Any, where: str) -> float:
    """A positive number (decimals exact, as the parser reads them), as a float."""
    v = float(number(value, what=where))
    if not v > 0:
        raise ModelError(f"must be positive, not {value}", field=where)
    return v


def measurement_noise(system, raw: Any, where: str) -> tuple:
    """``noise = { x1 = 1e-3, ... }``: the standard deviation of the noise on each measured
    signal (the states the observer and the controller read), one per state, 0 where not
    named; () when every one is 0 (no noise: the run is today's exactly)."""
    raw = plain(raw)
    names = [s.name for s in system.states]
    if not isinstance(raw, Mapping):
        raise ModelError("must be a table: measured state = standard deviation", field=where)
    for k in raw:
        if k not in names:
            raise ModelError(f"{k!r} is not a measured signal (the observer and the controller "
                             f"read the states: {', '.join(names)})", field=where)
    std = []
    for name in names:
        v = float(number(plain(raw.get(name, 0.0)), what=f"{where.rstrip('=')}.{name}"))
        if not v >= 0:
            raise ModelError(f"the standard deviation of {name} must not be negative, not {v}",
                             field=where)
        std.append(v)
    return tuple(std) if any(std) else ()


def seed(raw: Any, where: str) -> int:
    """A noise seed: a non-negative integer."""
    value = plain(raw)
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ModelError("must be a non-negative integer", field=where)
    return value


__all__ = ["measurement_noise", "plain", "positive", "seed"]
