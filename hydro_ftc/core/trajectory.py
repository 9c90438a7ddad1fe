"""Reference trajectories x_1d(t) with analytic derivatives up to the third (Assumption 1).

A trajectory is a callable ``traj(t) -> (x, xd, xdd, xddd)`` in m, m/s, m/s^2, m/s^3.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable, Tuple

from .plant import EXP_ZERO_BELOW

if TYPE_CHECKING:
    from .params import TrajectoryParams

Reference = Tuple[float, float, float, float]
"""(x, xd, xdd, xddd) in m, m/s, m/s^2, m/s^3."""

KIND_RAMP_HOLD = 'ramp_hold'
"""The ``trajectory.kind`` choice :func:`reference` tests for (the compiled core binds it to the
choice's index, hydro_ftc/core/batch.py)."""


def paper_trajectory(t: float, amplitude: float = 0.2, frequency_hz: float = 1.0) -> Reference:
    """Section 4: x_1d = atan(0.2 sin 2*pi*t) * (1 - exp(-0.1 t^3)) and its derivatives.

    x_1d = a(t) * b(t) with a = atan(s), s = A sin(w t), b = 1 - exp(-0.1 t^3); the paper has
    A = ``amplitude`` = 0.2 and w = 2 pi ``frequency_hz`` with 1 Hz.
    """
    w = 2.0 * math.pi * frequency_hz
    sw, cw = math.sin(w * t), math.cos(w * t)
    s = amplitude * sw
    s1 = amplitude * w * cw
    s2 = -amplitude * w * w * sw
    s3 = -amplitude * w ** 3 * cw
    q = 1.0 + s * s  # atan' = 1/q
    a = math.atan(s)
    a1 = s1 / q
    # d/dt (s1/q) = s2/q - 2 s s1^2 / q^2
    a2 = s2 / q - 2.0 * s * s1 * s1 / (q * q)
    # d/dt of a2
    a3 = (s3 / q - s2 * 2.0 * s * s1 / (q * q)
          - 2.0 * (s1 ** 3 + 2.0 * s * s1 * s2) / (q * q)
          + 8.0 * s * s * s1 ** 3 / (q ** 3))
    # exp of less than EXP_ZERO_BELOW is exactly 0.0: not called (every sample after 19.54 s,
    # where libm's underflow path costs ~25-32 ns a call against ~10)
    x3 = -0.1 * t ** 3
    e = 0.0 if x3 < EXP_ZERO_BELOW else math.exp(x3)
    b = 1.0 - e
    b1 = 0.3 * t * t * e
    b2 = (0.6 * t - 0.09 * t ** 4) * e
    b3 = (0.6 - 0.36 * t ** 3 - (0.6 * t - 0.09 * t ** 4) * 0.3 * t * t) * e
    x = a * b
    xd = a1 * b + a * b1
    xdd = a2 * b + 2.0 * a1 * b1 + a * b2
    xddd = a3 * b + 3.0 * a2 * b1 + 3.0 * a1 * b2 + a * b3
    return x, xd, xdd, xddd


def ramp_hold_reference(velocity_mps: float, ramp_duration_s: float, hold_s: float,
                        t: float) -> Reference:
    """Constant-velocity ramp/hold profile: hold, ramp up, hold, ramp back down, repeat.

    Starts at rest at 0 for ``hold_s``, ramps at +velocity for ``ramp_duration_s``, holds,
    ramps back at -velocity, and repeats. Velocity is piecewise constant, so the derivatives
    above the first are zero (the profile is not C^3 at the corners: Assumption 1 is violated
    there on purpose, as in a real machine-tool move).
    """
    period = 2.0 * (hold_s + ramp_duration_s)
    amp = velocity_mps * ramp_duration_s
    if t < 0.0:
        return 0.0, 0.0, 0.0, 0.0
    tau = t % period  # t >= 0: the same as math.fmod (exact)
    if tau < hold_s:
        return 0.0, 0.0, 0.0, 0.0
    tau -= hold_s
    if tau < ramp_duration_s:
        return velocity_mps * tau, velocity_mps, 0.0, 0.0
    tau -= ramp_duration_s
    if tau < hold_s:
        return amp, 0.0, 0.0, 0.0
    tau -= hold_s
    return amp - velocity_mps * tau, -velocity_mps, 0.0, 0.0


def reference(params: TrajectoryParams, t: float) -> Reference:
    """x_1d(t) and its first three derivatives for :class:`~hydro_ftc.core.params.TrajectoryParams`
    ``params`` (kind ``paper`` or ``ramp_hold``)."""
    if params.kind == KIND_RAMP_HOLD:
        return ramp_hold_reference(params.ramp_velocity_mps, params.ramp_duration_s,
                                   params.hold_s, t)
    return paper_trajectory(t, params.sine_amplitude, params.frequency_hz)


def make_ramp_hold(velocity_mps: float, ramp_duration_s: float,
                   hold_s: float) -> Callable[[float], Reference]:
    """The ramp/hold profile (:func:`ramp_hold_reference`) as a callable of t."""
    def traj(t: float) -> Reference:
        return ramp_hold_reference(velocity_mps, ramp_duration_s, hold_s, t)
    return traj


def make_trajectory(params: TrajectoryParams) -> Callable[[float], Reference]:
    """The trajectory selected by :class:`~hydro_ftc.core.params.TrajectoryParams` as
    ``traj(t)``."""
    if params.kind not in ('paper', 'ramp_hold'):
        raise ValueError(f'unknown trajectory kind {params.kind!r}')
    if params.kind == 'paper':
        amplitude, frequency = params.sine_amplitude, params.frequency_hz

        def paper(t: float) -> Reference:
            return paper_trajectory(t, amplitude, frequency)
        return paper
    return make_ramp_hold(params.ramp_velocity_mps, params.ramp_duration_s, params.hold_s)
