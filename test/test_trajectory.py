"""Trajectory derivatives against central finite differences (Assumption 1)."""
import math

import numpy as np
import pytest

from hydro_ftc.core.trajectory import make_ramp_hold, paper_trajectory


@pytest.mark.parametrize('t', [1e-3, 0.13, 0.5, 1.7, 2.25, 3.9, 6.0, 12.345, 29.99])
def test_paper_trajectory_derivatives_match_finite_differences(t):
    h = 1e-5
    for order in range(3):
        fd = (paper_trajectory(t + h)[order] - paper_trajectory(t - h)[order]) / (2 * h)
        analytic = paper_trajectory(t)[order + 1]
        assert analytic == pytest.approx(fd, rel=1e-4, abs=1e-5 * (1 + abs(fd)))


def test_paper_trajectory_values():
    # x_1d(0) = 0 with zero derivatives: V3(0) = 0 as the paper says.
    assert paper_trajectory(0.0) == (0.0, 0.0, 0.0, 0.0)
    t = 10.25  # envelope ~1: atan(0.2 sin(pi/2 + 20 pi)) = atan(0.2)
    assert paper_trajectory(t)[0] == pytest.approx(math.atan(0.2), rel=1e-12)


def test_ramp_hold_velocity_is_derivative_of_position():
    traj = make_ramp_hold(0.1, 1.0, 0.5)
    ts = np.linspace(0.01, 8.0, 800)
    for t in ts:
        x, v, _, _ = traj(t)
        fd = (traj(t + 1e-6)[0] - traj(t - 1e-6)[0]) / 2e-6
        if abs(fd - v) > 1e-6:  # only at the corners
            assert min(abs(math.fmod(t, 3.0) - c) for c in (0.5, 1.5, 2.0, 3.0, 0.0)) < 1e-5
    assert traj(1.5)[0] == pytest.approx(0.1)
    assert traj(3.0 + 0.25)[0] == pytest.approx(0.0)


@pytest.mark.parametrize('t', [7.0, 10.0, 19.0, 19.53, 19.5396, 19.54, 19.55, 20.0, 60.0, 1e4])
def test_paper_trajectory_skips_only_an_exact_zero(t, monkeypatch):
    """exp(-0.1 t^3) is not called where it is exactly 0.0 (t > 19.54 s): the same values, bit
    for bit, as with exp called at every t (campaign tables are written to the last bit)."""
    from hydro_ftc.core import trajectory
    for tt in (t, math.nextafter(t, 0.0), math.nextafter(t, math.inf)):
        fast = paper_trajectory(tt)
        monkeypatch.setattr(trajectory, 'EXP_ZERO_BELOW', -math.inf)
        plain = paper_trajectory(tt)
        monkeypatch.undo()
        assert fast == plain
