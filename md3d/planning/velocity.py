"""Velocity profiles for time reallocation: normalised speed over a stage and its integral (progress)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from md3d.errors import InputError


@dataclass(frozen=True)
class VelocityProfile:
    """A speed shape on u in [0, 1] with unit area: `speed(u)` and `progress(u)` = its integral (0 -> 1)."""

    name: str
    speed: Callable[[np.ndarray], np.ndarray]
    progress: Callable[[np.ndarray], np.ndarray]


def _sine() -> VelocityProfile:
    return VelocityProfile(
        "sine",
        lambda u: 0.5 * np.pi * np.sin(np.pi * u),
        lambda u: 0.5 * (1.0 - np.cos(np.pi * u)),
    )


def _minjerk() -> VelocityProfile:
    return VelocityProfile(
        "minjerk",
        lambda u: 30.0 * u**2 - 60.0 * u**3 + 30.0 * u**4,
        lambda u: 10.0 * u**3 - 15.0 * u**4 + 6.0 * u**5,
    )


def _constant() -> VelocityProfile:
    return VelocityProfile("constant", lambda u: np.ones_like(u), lambda u: np.asarray(u, dtype=np.float64))


def _trapezoid(ramp: float) -> VelocityProfile:
    """Linear ramp up over the first `ramp` of the stage, cruise, linear ramp down over the last `ramp`."""
    if not 0.0 < ramp <= 0.5:
        raise InputError(f"velocity.ramp: expected a fraction in (0, 0.5], got {ramp!r}")
    top = 1.0 / (1.0 - ramp)

    def speed(u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=np.float64)
        return top * np.clip(np.minimum(u, 1.0 - u) / ramp, 0.0, 1.0)

    def progress(u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=np.float64)
        rise = 0.5 * top * u**2 / ramp
        cruise = 0.5 * top * ramp + top * (u - ramp)
        fall = 1.0 - 0.5 * top * (1.0 - u) ** 2 / ramp
        return np.where(u < ramp, rise, np.where(u <= 1.0 - ramp, cruise, fall))

    return VelocityProfile("trapezoid", speed, progress)


PROFILES = ("sine", "trapezoid", "minjerk", "constant")


def get_profile(name: str, ramp: float = 0.25) -> VelocityProfile:
    """The velocity profile called `name` (one of PROFILES); `ramp` only shapes the trapezoid."""
    if name == "sine":
        return _sine()
    if name == "trapezoid":
        return _trapezoid(float(ramp))
    if name == "minjerk":
        return _minjerk()
    if name == "constant":
        return _constant()
    raise InputError(f"velocity profile: expected one of {', '.join(PROFILES)}, got {name!r}")
