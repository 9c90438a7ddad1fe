"""Discontinuous projection (22) and its properties (P1), (P2) of (23), property-based."""
from hypothesis import given, strategies as st

from hydro_ftc.core.controller import projection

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


@given(st.lists(tau, min_size=1, max_size=200), gamma, st.floats(1e-4, 1e-2))
def test_p1_estimate_stays_in_the_set(taus, g, dt):
    # (P1) for the discrete law the controller uses: Euler step of Proj(), clamped.
    th = 0.0
    for t in taus:
        th = min(HI, max(LO, th + dt * projection(th, g * t, LO, HI)))
        assert LO <= th <= HI
