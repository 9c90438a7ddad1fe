"""Controller/detector equations: f1 > 0 (21), Theorem 5 bound (41), controller consistency."""
import itertools
import math

import numpy as np
import pytest

from hydro_ftc.core.controller import (ControllerMemory, DesignModel, MeasuredState, control_law,
                                       input_gain)
from hydro_ftc.core.detector import decay_rate, threshold_vr
from hydro_ftc.core.params import load_scenario
from hydro_ftc.core.trajectory import paper_trajectory

from conftest import BOTH_CORES


def law(dm, t, y, v, a, p1, p2, flag_prev, theta_hat=0.0, T=1e-3):
    """One sample of the pure control law (34), (47) at ``t`` on the paper's reference:
    ``(ControlOutput, theta_hat for the next sample)``."""
    out, memory = control_law(dm, paper_trajectory(t), MeasuredState(y, v, a, p1, p2),
                              ControllerMemory(theta_hat), flag_prev, T)
    return out, memory.theta_hat


def test_input_gain_positive_over_admissible_box():
    s = load_scenario()
    dm = DesignModel.from_params(s.plant, s.design)
    p = s.plant
    eps = 1.0  # Pa inside the open box P_r < P < P_s (Assumption 2)
    ys = np.linspace(p.y_min_m, p.y_max_m, 9)
    ps = np.linspace(p.pr_pa + eps, p.ps_pa - eps, 9)
    for y, p1, p2, sign in itertools.product(ys, ps, ps, (True, False)):
        assert input_gain(dm, y, p1, p2, sign) > 0.0
    # f1 of (18) with R1, R2 of (15) at one state, u >= 0 and u < 0
    y, p1, p2 = 0.02, 4.0e6, 2.5e6
    v1, v2 = p.v01_m3 + p.a1_m2 * y, p.v02_m3 - p.a2_m2 * y
    g = p.beta_e_pa * p.kq * p.ki_apv
    pos = (p.a1_m2 * math.sqrt(p.ps_pa - p1) / v1 + p.a2_m2 * math.sqrt(p2 - p.pr_pa) / v2) * g
    neg = (p.a1_m2 * math.sqrt(p1 - p.pr_pa) / v1 + p.a2_m2 * math.sqrt(p.ps_pa - p2) / v2) * g
    assert input_gain(dm, y, p1, p2, True) == pytest.approx(pos, rel=1e-12)
    assert input_gain(dm, y, p1, p2, False) == pytest.approx(neg, rel=1e-12)


def test_decay_rate_and_threshold_match_section_4():
    s = load_scenario()
    lam = decay_rate(s.design, s.plant.m_kg)
    assert lam == 100.0  # "the converging rate lambda = 100"
    eps = s.design.eps2 + s.design.eps3
    assert threshold_vr(0.0, 0.0, lam, eps) == 0.0
    assert threshold_vr(1.0, 0.0, lam, eps) == pytest.approx(eps / lam, rel=1e-12)
    assert threshold_vr(0.01, 5.0, lam, eps) == pytest.approx(
        math.exp(-1) * 5 + eps / lam * (1 - math.exp(-1)))


def test_delta_q_tolerates_about_1_lpm():
    # Section 4: delta_q = 7200 "means that about 1 L/min internal leakage fault flow can be
    # tolerant": |q_f| = theta f3 <= delta_q  <=>  leak flow <= delta_q / ((A1/V1 + A2/V2) beta)
    s = load_scenario()
    p = s.plant
    per_flow = (p.a1_m2 / p.v01_m3 + p.a2_m2 / p.v02_m3) * p.beta_e_pa
    assert s.design.delta_q / per_flow * 60000 == pytest.approx(1.0, abs=0.02)


@pytest.mark.parametrize('core', BOTH_CORES)
def test_v3_bounded_by_vr_when_plant_equals_design_model(core):
    # Theorem 5 (41) with d~ = 0: static valve, no Stribeck/Coulomb friction in either model,
    # B identical, no saturation reached, controller at 10 kHz; slight fault within delta_q.
    # 40 000 samples: the compiled core in the quick run, the reference one in the full suite.
    over = {'plant.valve_model': 'static', 'plant.fc_n': 0.0, 'plant.fs_n': 0.0,
            'design.a_f_n': 0.0, 'plant.substeps': 1, 'sim.control_period_s': 1e-4,
            'sim.duration_s': 4.0, 'design.controller': 'nrc', 'fault.ct': 8e-9,
            'fault.t_f_s': 1.0, 'fault.mu': 10.0}
    s = load_scenario(overrides=over)
    trace, m = core(s)
    assert m['max_abs_u_v'] < s.plant.u_max_v
    assert m['max_v3_over_vr'] <= 1.0
    assert m['first_detection_s'] is None


def test_model_acceleration_option_changes_only_alpha2_dot():
    s = load_scenario()
    dm_meas = DesignModel.from_params(s.plant, s.design)
    s2 = load_scenario(overrides={'design.acceleration': 'model'})
    dm_model = DesignModel.from_params(s2.plant, s2.design)
    y, v, p1, p2 = 0.05, 0.3, 4.0e6, 3.0e6
    a_model = (dm_meas.a1 * p1 - dm_meas.a2 * p2 - dm_meas.b * v
               - dm_meas.a_f * math.atan(900 * v)) / dm_meas.m
    c1, _ = law(dm_meas, 2.1, y, v, a_model, p1, p2, False)
    c2, _ = law(dm_model, 2.1, y, v, 123.0, p1, p2, False)
    assert c1.u_unsat_v == pytest.approx(c2.u_unsat_v, rel=1e-12)
    assert c1.z3_n == c2.z3_n


def test_ftc_adapts_only_while_flag_is_set():
    s = load_scenario()
    dm = DesignModel.from_params(s.plant, s.design)
    T = 1e-3
    for p1, p2 in ((3.0e6, 3.5e6), (4.0e6, 3.0e6), (3.6e6, 3.4e6)):
        out, theta = law(dm, 2.0, 0.0, 0.0, 0.0, p1, p2, False, 3e-7, T)
        assert theta == 3e-7 and not out.ftc_active  # I_m = 0: no adaptation (47)
        out, theta = law(dm, 2.0, 0.0, 0.0, 0.0, p1, p2, True, theta, T)
        # f3 of (18) at y = 0 (V1 = V01, V2 = V02) and z3 of (26), worked out here
        p, d = s.plant, s.design
        pl = p1 - p2
        f3 = (p.a1_m2 / p.v01_m3 + p.a2_m2 / p.v02_m3) * p.beta_e_pa * \
            math.copysign(math.sqrt(abs(pl)), pl)
        xd, xd1, xd2, _ = paper_trajectory(2.0)
        z2 = -xd1 - d.k1 * xd
        k2 = d.k2s1 + d.delta_d_n ** 2 / (4.0 * d.eps2)                  # (29)
        alpha2 = d.a_f_n * math.atan(0.0) + p.m_kg * (xd2 + d.k1 * xd1) - k2 * z2
        z3 = p.a1_m2 * p1 - p.a2_m2 * p2 - alpha2
        assert out.z3_n == pytest.approx(z3, rel=1e-12)
        expected = min(dm.theta_max, max(dm.theta_min, 3e-7 + T * d.gamma * (-f3 * z3)))
        assert out.ftc_active and out.theta_hat == 3e-7  # the sample uses the old estimate
        assert theta == pytest.approx(expected, rel=1e-12)
        assert theta != 3e-7


def test_nrc_never_adapts():
    s = load_scenario(overrides={'design.controller': 'nrc'})
    dm = DesignModel.from_params(s.plant, s.design)
    theta = 0.0
    for _ in range(5):
        out, theta = law(dm, 2.0, 0.0, 0.0, 0.0, 3.0e6, 3.5e6, True, theta)
    assert theta == 0.0 and not out.ftc_active
