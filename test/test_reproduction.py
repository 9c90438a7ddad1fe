"""Reproduction of the paper's Section 4 (docs/reproduction.md) and the 1 kHz defaults.

`ideal/` is the paper's idealised reading; the top-level scenarios are the realistic 1 kHz
setting with the remedies of docs/remedies.md. Full 30 s runs, cached per session, where
the claim is about the whole run; a claim about the first detection before time T runs to just
past T (the simulation is causal and noise-free here: the same samples up to T, so the same
first detection, or none, before T).

The idealised reading runs at 10 kHz (300 000 samples per 30 s run, ~60-90 s each in the
reference core): its claims are checked on the compiled core (~2 s each), and
test_ideal_compiled_core_equals_the_reference_one asserts that the two cores agree there,
sample for sample, through the onset, the detection and the adaptation.
"""
import functools

import pytest

from hydro_ftc.core.params import load_scenario
from hydro_ftc.core.simulator import simulate

from conftest import BOTH_CORES, SCENARIOS, compiled_core, reference_core


@functools.lru_cache(maxsize=None)
def run(folder, case, controller='ftc', duration_s=None, core=simulate):
    """The metrics of ``folder/case.yaml`` (its 30 s, or ``duration_s``) by ``core``."""
    path = SCENARIOS / folder / f'{case}.yaml'
    over = {'design.controller': controller}
    if duration_s is not None:
        over['sim.duration_s'] = duration_s
    return core(load_scenario(path, over))[1]


# ---- the paper's idealised reading ------------------------------------------------------
def ideal(case, controller='ftc'):
    """The metrics of the 30 s ``ideal/case.yaml`` run (compiled core)."""
    return run('ideal', case, controller, core=compiled_core)


@pytest.mark.slow
def test_ideal_compiled_core_equals_the_reference_one():
    """ideal/case1 to 6.1 s at 10 kHz (T_f 6 s, detected at ~6.014 s, FTC adapting from there):
    every trace field and every metric of the two cores equal to 1e-9."""
    from test_batch import assert_metrics_close, assert_traces_equal
    s = load_scenario(SCENARIOS / 'ideal' / 'case1.yaml', {'sim.duration_s': 6.1})
    ref, ref_metrics = reference_core(s)
    assert ref_metrics['first_detection_s'] is not None and ref['ftc_active'].any()
    got, metrics = compiled_core(s)
    assert_traces_equal(got, ref)
    assert_metrics_close(metrics, ref_metrics)


@pytest.mark.slow
@pytest.mark.parametrize('case', ['fault_free', 'case3'])
def test_ideal_no_alarm_without_severe_fault(case):
    m = ideal(case)
    assert m['sim_seconds'] == pytest.approx(30.0)
    assert m['first_detection_s'] is None


@pytest.mark.slow
def test_ideal_case1_detected_immediately():
    m = ideal('case1')
    assert 6.0 <= m['first_detection_s'] <= 6.0 + 0.020
    assert m['alarm_time_before_fault_s'] == 0.0


@pytest.mark.slow
def test_ideal_case1_leak_flow_near_38_lpm_and_input_near_10_v():
    m = ideal('case1', 'nrc')
    assert 37.0 <= m['max_leak_flow_lpm'] <= 39.0
    assert m['max_abs_u_v'] >= 9.5


@pytest.mark.slow
def test_ideal_case2_detected_near_6_33_s_and_theta_converges():
    m = ideal('case2')
    assert 6.33 - 0.10 <= m['first_detection_s'] <= 6.33 + 0.10
    assert m['theta_hat_rel_error'] <= 0.02


@pytest.mark.slow
def test_ideal_ftc_beats_nrc_after_a_severe_fault():
    for case in ('case1', 'case2'):
        assert ideal(case)['rms_z1_m_last5'] < 0.5 * ideal(case, 'nrc')['rms_z1_m_last5']


# ---- the realistic 1 kHz defaults --------------------------------------------------------
@pytest.mark.parametrize('core', BOTH_CORES)
def test_realistic_no_false_alarm_over_30_s(core):
    m = run('', 'fault_free', core=core)
    assert m['sim_seconds'] == pytest.approx(30.0)
    assert m['first_detection_s'] is None


@pytest.mark.parametrize('core', BOTH_CORES)
def test_realistic_case1_detected_within_50_ms(core):
    m = run('', 'case1', duration_s=6.1, core=core)  # T_f 6 s: no alarm before it, one by 6.05 s
    assert 6.0 <= m['first_detection_s'] <= 6.050


@pytest.mark.parametrize('core', BOTH_CORES)
def test_realistic_case2_detected_by_7_s(core):
    m = run('', 'case2', duration_s=7.1, core=core)
    assert 6.0 < m['first_detection_s'] <= 7.0


@pytest.mark.parametrize('core', BOTH_CORES)
def test_realistic_case3_tolerated(core):
    m = run('', 'case3', core=core)
    assert m['sim_seconds'] == pytest.approx(30.0)
    assert m['first_detection_s'] is None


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
    m = compiled_core(load_scenario(path, {'design.adapt_when_saturated': False}))[1]
    assert m['theta_hat_rel_error'] <= 0.02
    assert ideal('case1')['theta_hat_final'] == pytest.approx(6e-7, rel=0.05)
