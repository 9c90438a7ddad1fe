"""Plant model: fault profile (12), leakage (11), friction (2)-(3), invariants of integration."""
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.engine import PlantStage
from hydro_ftc.core.plant import (M3PS_TO_LPM, fault_profile, leakage_flow_m3ps,
                                  stribeck_friction_n, valve_flows_m3ps)
from hydro_ftc.core.params import FaultParams


def test_fault_profile_abrupt_and_incipient_shapes():
    abrupt = FaultParams(ct=4.5e-7, mu=10.0, t_f_s=6.0)
    incipient = FaultParams(ct=1e-7, mu=0.5, t_f_s=6.0)
    assert fault_profile(5.999, abrupt) == 0.0
    assert fault_profile(6.0, abrupt) == 0.0
    assert fault_profile(6.5, abrupt) == pytest.approx(1 - math.exp(-5))
    assert fault_profile(6.0 + 1 / 0.5, incipient) == pytest.approx(1 - math.exp(-1))
    ts = np.linspace(6, 20, 200)
    eta = [fault_profile(t, incipient) for t in ts]
    assert all(b >= a for a, b in zip(eta, eta[1:]))  # monotone
    assert eta[-1] < 1.0 and eta[-1] > 0.99


def test_leakage_is_odd_in_load_pressure_and_matches_eq_11():
    s = load_scenario()
    fault = FaultParams(ct=4.5e-7, mu=10.0, t_f_s=0.0)
    for pl in (2e6, 5e5):
        q = leakage_flow_m3ps(3.5e6 + pl / 2, 3.5e6 - pl / 2, 100.0, s.plant, fault)
        assert q == pytest.approx(s.plant.cl_m3ps_pa * pl + 4.5e-7 * math.sqrt(pl), rel=1e-9)
        q_neg = leakage_flow_m3ps(3.5e6 - pl / 2, 3.5e6 + pl / 2, 100.0, s.plant, fault)
        assert q_neg == pytest.approx(-q, rel=1e-12)
    # The paper's Case 1 figure: ~38 L/min of fault leak at P_L ~ 2 MPa (the plant's (11)
    # with and without the fault, in L/min)
    no_fault = FaultParams(ct=0.0, mu=10.0, t_f_s=0.0)
    q = leakage_flow_m3ps(4.5e6, 2.5e6, 100.0, s.plant, fault)
    q0 = leakage_flow_m3ps(4.5e6, 2.5e6, 100.0, s.plant, no_fault)
    assert q0 == pytest.approx(s.plant.cl_m3ps_pa * 2e6, rel=1e-12)
    assert (q - q0) * M3PS_TO_LPM == pytest.approx(38.2, abs=0.1)
    assert M3PS_TO_LPM == 60000.0


def test_valve_load_flow_is_63_lpm_at_full_input():
    s = load_scenario()
    q1, _ = valve_flows_m3ps(s.plant.ki_apv * 10.0, s.plant.pr_pa, 0.0, s.plant, s.plant.ps_pa,
                             s.plant.kq)
    assert q1 * M3PS_TO_LPM == pytest.approx(63.0, abs=0.1)  # Section 4: 63 L/min


def test_stribeck_friction_standard_form():
    p = load_scenario().plant
    # far above the Stribeck velocity: Coulomb + viscous
    assert stribeck_friction_n(0.5, p) == pytest.approx(p.fc_n + p.b_nspm * 0.5, rel=1e-6)
    # at v = v_s: fc + (fs - fc) e^-1 (v >> friction_reg so tanh ~ 1)
    expected = p.fc_n + (p.fs_n - p.fc_n) * math.exp(-1.0) + p.b_nspm * p.stribeck_velocity_mps
    assert stribeck_friction_n(p.stribeck_velocity_mps, p) == pytest.approx(expected, rel=1e-4)
    assert stribeck_friction_n(-0.2, p) == -stribeck_friction_n(0.2, p)
    assert stribeck_friction_n(0.0, p) == 0.0


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-15.0, 15.0), min_size=20, max_size=60),
       st.sampled_from(['static', 'first_order', 'second_order']),
       st.sampled_from([0.0, 1.2e-8, 4.5e-7]))
def test_pressures_and_position_stay_admissible(inputs, valve, ct):
    s = load_scenario(overrides={'plant.valve_model': valve, 'fault.ct': ct, 'fault.t_f_s': 0.0})
    plant = PlantStage(s)
    for u in inputs:
        for _ in range(20):  # bang-bang inputs held 20 ms
            plant.apply(u)
            y, v, p1, p2, _, _ = plant.x
            assert s.plant.pr_pa <= p1 <= s.plant.ps_pa
            assert s.plant.pr_pa <= p2 <= s.plant.ps_pa
            assert s.plant.y_min_m <= y <= s.plant.y_max_m
            assert math.isfinite(v)


def test_single_rod_geometry_is_supported():
    s = load_scenario(overrides={'plant.a2_m2': 0.96e-4, 'plant.p2_0_pa': 7.0e6,
                                 'plant.p1_0_pa': 3.5e6})
    plant = PlantStage(s)
    # A1 P1 = A2 P2: no net force, at rest
    assert plant.sample(0)[0].a_mps2 == pytest.approx(0.0, abs=1e-9)
    plant.apply(2.0)
    assert plant.x[1] > 0.0  # positive input extends the rod


def test_rk4_substeps_converge():
    base = load_scenario(None,
                         {'fault.ct': 4.5e-7, 'fault.t_f_s': 0.0})
    finals = {}
    for n in (2, 8, 32):
        s = with_overrides(base, {'plant.substeps': n})
        plant = PlantStage(s)
        for k in range(200):
            plant.apply(3.0 * math.sin(2 * math.pi * k / 100))
        finals[n] = np.array(plant.x[:4])
    scale = np.array([1e-3, 1e-2, 1e4, 1e4])
    assert np.all(np.abs(finals[8] - finals[32]) / scale < 1e-3)
    assert np.all(np.abs(finals[8] - finals[32]) <= np.abs(finals[2] - finals[32]) + 1e-12)


PLANT = load_scenario().plant


@settings(max_examples=400, deadline=None)
@given(v=st.one_of(st.floats(-2.0, 2.0), st.floats(-1e3, 1e3)),
       vs=st.floats(1e-4, 0.1), sigma=st.floats(0.1, 10.0) | st.sampled_from([1.0, 2.0, 3.0]))
def test_stribeck_factor_is_the_plain_formula_bit_for_bit(v, vs, sigma):
    """The fast path of stribeck_factor (no pow / exp where the value is 0.0) gives exactly
    exp(-(|v|/v_s)^sigma): campaign tables are written to the last bit (repr)."""
    from hydro_ftc.core.plant import stribeck_factor
    p = dataclasses.replace(PLANT, stribeck_velocity_mps=vs, stribeck_sigma=sigma)
    assert stribeck_factor(v, p) == math.exp(-(abs(v) / vs) ** sigma)


@pytest.mark.parametrize('r', [27.0, 27.3, 27.32, 27.33, 28.0, 30.0, 1e3])
@pytest.mark.parametrize('sigma', [2.0, 2.0 + 1e-12, 2.5, 10.0])
def test_stribeck_factor_at_the_edge_of_its_fast_path(r, sigma):
    from hydro_ftc.core.plant import stribeck_factor
    p = dataclasses.replace(PLANT, stribeck_sigma=sigma)
    for v in (r * p.stribeck_velocity_mps, math.nextafter(r * p.stribeck_velocity_mps, 0.0)):
        assert stribeck_factor(v, p) == math.exp(-(abs(v) / p.stribeck_velocity_mps) ** sigma)


@pytest.mark.parametrize('t', [7.0, 7.08, 7.44, 7.45, 7.46, 7.5, 20.0])
def test_threshold_vr_skips_only_an_exact_zero(t):
    from hydro_ftc.core.detector import threshold_vr
    lam, v3_0, eps = 100.0, 3.0, 0.2
    e = math.exp(-lam * t)
    assert threshold_vr(t, v3_0, lam, eps) == e * v3_0 + eps / lam * (1.0 - e)
