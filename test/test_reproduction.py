"""Reproduction of the paper's Section 4 (docs/reproduction.md) and the 1 kHz defaults.

`ideal/` is the paper's idealised reading; the top-level scenarios are the realistic 1 kHz
setting with the remedies of docs/remedies.md. Full 30 s runs, cached per session.
"""
import functools

import pytest

from hydro_ftc.core.params import load_scenario
from hydro_ftc.core.simulator import simulate

from conftest import SCENARIOS


@functools.lru_cache(maxsize=None)
def run(folder, case, controller='ftc'):
    path = SCENARIOS / folder / f'{case}.yaml'
    return simulate(load_scenario(path, {'design.controller': controller}))[1]


# ---- the paper's idealised reading ------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize('case', ['fault_free', 'case3'])
def test_ideal_no_alarm_without_severe_fault(case):
    m = run('ideal', case)
    assert m['sim_seconds'] == pytest.approx(30.0)
    assert m['first_detection_s'] is None


@pytest.mark.slow
def test_ideal_case1_detected_immediately():
    m = run('ideal', 'case1')
    assert 6.0 <= m['first_detection_s'] <= 6.0 + 0.020
    assert m['alarm_time_before_fault_s'] == 0.0


@pytest.mark.slow
def test_ideal_case1_leak_flow_near_38_lpm_and_input_near_10_v():
    m = run('ideal', 'case1', 'nrc')
    assert 37.0 <= m['max_leak_flow_lpm'] <= 39.0
    assert m['max_abs_u_v'] >= 9.5


@pytest.mark.slow
def test_ideal_case2_detected_near_6_33_s_and_theta_converges():
    m = run('ideal', 'case2')
    assert 6.33 - 0.10 <= m['first_detection_s'] <= 6.33 + 0.10
    assert m['theta_hat_rel_error'] <= 0.02


@pytest.mark.slow
def test_ideal_ftc_beats_nrc_after_a_severe_fault():
    for case in ('case1', 'case2'):
        assert run('ideal', case)['rms_z1_m_last5'] < 0.5 * run('ideal', case, 'nrc')[
            'rms_z1_m_last5']


# ---- the realistic 1 kHz defaults --------------------------------------------------------
def test_realistic_no_false_alarm_over_30_s():
    m = run('', 'fault_free')
    assert m['sim_seconds'] == pytest.approx(30.0)
    assert m['first_detection_s'] is None


def test_realistic_case1_detected_within_50_ms():
    m = run('', 'case1')
    assert 6.0 <= m['first_detection_s'] <= 6.050


def test_realistic_case2_detected_by_7_s():
    m = run('', 'case2')
    assert 6.0 < m['first_detection_s'] <= 7.0


def test_realistic_case3_tolerated():
    assert run('', 'case3')['first_detection_s'] is None


def test_paper_design_parameters_false_alarm_at_1_khz():
    # The motivation of the remedies: Table 2 as printed raises I_m without a fault at 1 kHz.
    path = SCENARIOS / 'fault_free.yaml'
    s = load_scenario(path, {'design.sf_slope_spm': 900.0, 'design.eps2': 1.0,
                             'detector.persistence_s': 0.0, 'sim.duration_s': 3.0})
    m = simulate(s)[1]
    assert m['first_detection_s'] is not None and m['max_v3_over_vr'] > 5.0


@pytest.mark.slow
def test_ideal_case1_anti_windup_option_recovers_the_fault_level():
    # With (47) as written, theta_hat winds up to theta_max in Case 1 (u saturates at the
    # stroke ends); holding it while saturated gives the leak level (docs/reproduction.md).
    path = SCENARIOS / 'ideal' / 'case1.yaml'
    m = simulate(load_scenario(path, {'design.adapt_when_saturated': False}))[1]
    assert m['theta_hat_rel_error'] <= 0.02
    assert run('ideal', 'case1')['theta_hat_final'] == pytest.approx(6e-7, rel=0.05)
