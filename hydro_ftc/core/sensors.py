"""Measurement model between the plant's true state and what the controller and detector see
(no ROS import).

The paper assumes perfect full-state measurements (Section 3.1). A real actuator has an encoder
of finite resolution, pressure transducers with noise and an ADC step, and often no velocity or
acceleration sensor. Per channel (y, v, a, P1, P2): measured = quantise(true + bias + sigma n),
n ~ N(0, 1) from a seeded PCG64 stream (``sensor.seed``), quantisation q round(x / q) for y
(``quant_y_m``) and each pressure channel (``quant_p1_pa``, ``quant_p2_pa``: two
transducers, each with its own ADC step), 0 = off. With ``velocity: estimated``
the velocity and acceleration are not measured but estimated from the measured position:

    v_raw,k = (y_k - y_k-1) / T,   v_k = v_k-1 + alpha (v_raw,k - v_k-1),
    a_raw,k = (v_k - v_k-1) / T,   a_k = a_k-1 + alpha (a_raw,k - a_k-1),

a backward difference through a first-order low-pass with alpha = 1 - exp(-2 pi f_c T)
(``filter_cutoff_hz``), starting at rest (v_0 = a_0 = 0).

Every run draws exactly 5 normals per sample (also the estimated channels, whose normals are
unused), so the stream - and therefore the noise of every sample - is the same offline, in the
compiled batch and in the node graph for one seed. All off (the defaults): the measurement is
the true state, bit for bit.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Sequence, Tuple

if TYPE_CHECKING:
    from .params import SensorParams

NOISE_CHANNELS = 5
"""Normals drawn per sample: y, v, a, P1, P2."""

VELOCITY_ESTIMATED = 'estimated'
"""The ``sensor.velocity`` choice :func:`measure` tests for (the compiled core binds it to the
choice's index, hydro_ftc/core/batch.py)."""


def sensors_enabled(sp: SensorParams) -> bool:
    """True if the measurement model changes anything (else the true state is measured)."""
    return (sp.noise_y_m > 0.0 or sp.noise_v_mps > 0.0 or sp.noise_a_mps2 > 0.0
            or sp.noise_p1_pa > 0.0 or sp.noise_p2_pa > 0.0 or sp.quant_y_m > 0.0
            or sp.quant_p1_pa > 0.0 or sp.quant_p2_pa > 0.0 or sp.bias_y_m != 0.0
            or sp.bias_v_mps != 0.0 or sp.bias_a_mps2 != 0.0 or sp.bias_p1_pa != 0.0
            or sp.bias_p2_pa != 0.0
            or sp.velocity == VELOCITY_ESTIMATED)


def quantise(x: float, step: float) -> float:
    """x rounded to the nearest multiple of ``step`` (half up); ``step`` 0 = unchanged."""
    if step > 0.0:
        return step * math.floor(x / step + 0.5)
    return x


EstimatorState = Tuple[float, float, float, bool]
"""The velocity estimator's state (y_prev, v_est, a_est, started)."""


def initial_estimator_state() -> EstimatorState:
    """(y_prev, v_est, a_est, started) before the first sample."""
    return (0.0, 0.0, 0.0, False)


def measure(sp: SensorParams, period_s: float, y: float, v: float, a: float, p1: float,
            p2: float, noise: Sequence[float], est: EstimatorState
            ) -> Tuple[float, float, float, float, float, EstimatorState]:
    """Measured ``(y, v, a, p1, p2)`` of the true values and the estimator state after it.

    ``noise``: 5 standard normals (y, v, a, P1, P2); ``est``: the estimator state
    (:func:`initial_estimator_state`). Returns ``(ym, vm, am, p1m, p2m, est)``.
    """
    ym = quantise(y + sp.bias_y_m + sp.noise_y_m * noise[0], sp.quant_y_m)
    p1m = quantise(p1 + sp.bias_p1_pa + sp.noise_p1_pa * noise[3], sp.quant_p1_pa)
    p2m = quantise(p2 + sp.bias_p2_pa + sp.noise_p2_pa * noise[4], sp.quant_p2_pa)
    if sp.velocity == VELOCITY_ESTIMATED:
        y_prev, v_est, a_est, started = est
        vm, am = 0.0, 0.0
        if started:
            alpha = 1.0 - math.exp(-2.0 * math.pi * sp.filter_cutoff_hz * period_s)
            vm = v_est + alpha * ((ym - y_prev) / period_s - v_est)
            am = a_est + alpha * ((vm - v_est) / period_s - a_est)
        return ym, vm, am, p1m, p2m, (ym, vm, am, True)
    vm = v + sp.bias_v_mps + sp.noise_v_mps * noise[1]
    am = a + sp.bias_a_mps2 + sp.noise_a_mps2 * noise[2]
    return ym, vm, am, p1m, p2m, est
