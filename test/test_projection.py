"""Discontinuous projection (22) and its properties (P1), (P2) of (23), property-based."""
from dataclasses import replace

from hypothesis import given, settings, strategies as st

from hydro_ftc.core.controller import (ControllerMemory, DesignModel, MeasuredState, control_law,
                                       projection)
from hydro_ftc.core.params import load_scenario

LO, HI = 0.0, 6e-7
theta = st.floats(min_value=LO, max_value=HI, allow_nan=False)
rate = st.floats(min_value=-1e-3, max_value=1e-3, allow_nan=False)
gamma = st.floats(min_value=1e-25, max_value=1e-15, allow_nan=False)
tau = st.floats(min_value=-1e12, max_value=1e12, allow_nan=False)


@given(theta, theta, gamma, tau)
def test_p2_projection_never_hurts_learning(theta_hat, theta_true, g, t):
    # (P2): theta_tilde (Gamma^-1 Proj(Gamma tau) - tau) <= 0 for theta_true in Omega.
    proj = projection(theta_hat, g * t, LO, HI)
    if proj == g * t:
        return  # unprojected: Gamma^-1 Proj(Gamma tau) - tau = 0 exactly
    assert proj == 0.0
    assert (theta_hat - theta_true) * (0.0 - t) <= 0.0


@given(st.sampled_from([LO, HI]), rate)
def test_projection_stops_outward_motion_at_the_bounds(bound, r):
    out = projection(bound, r, LO, HI)
    if (bound == HI and r > 0) or (bound == LO and r < 0):
        assert out == 0.0
    else:
        assert out == r


_S = load_scenario()
_DM = replace(DesignModel.from_params(_S.plant, _S.design), theta_min=LO, theta_max=HI,
              adaptive=True, freeze_saturated=False)
_P = _S.plant
state = st.builds(MeasuredState, st.floats(_P.y_min_m, _P.y_max_m), st.floats(-0.5, 0.5),
                  st.floats(-50.0, 50.0), st.floats(_P.pr_pa + 1.0, _P.ps_pa - 1.0),
                  st.floats(_P.pr_pa + 1.0, _P.ps_pa - 1.0))
ref = st.tuples(*[st.floats(-0.3, 0.3)] * 4)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(ref, state), min_size=1, max_size=100), st.floats(1e-15, 1e-9),
       st.floats(1e-4, 1e-2))
def test_p1_estimate_stays_in_the_set(steps, g, dt):
    """(P1) for the discrete law the controller runs: the adaptation of control_law (one Euler
    step of Proj(gamma tau), clamped) keeps theta_hat in [theta_min, theta_max], whatever the
    states - with gains large enough that one step can leave the set."""
    dm = replace(_DM, gamma=g)
    memory = ControllerMemory(0.0)
    for r, x in steps:
        out, memory = control_law(dm, r, x, memory, True, dt)
        assert out.ftc_active
        assert LO <= memory.theta_hat <= HI
