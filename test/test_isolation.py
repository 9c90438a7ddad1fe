"""Fault isolation (hydro_ftc/core/isolation.py, issue 17): the residual signatures, the
decision of the closed loop for every fault class, its evidence, and the FTC policy."""
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst

from hydro_ftc.core import isolation as iso
from hydro_ftc.core.params import load_scenario

from conftest import BOTH_CORES

GOOD = {'sensor.noise_y_m': 1.0e-6, 'sensor.quant_y_m': 1.0e-6, 'sensor.noise_v_mps': 1.0e-3,
        'sensor.noise_a_mps2': 0.1, 'sensor.noise_p1_pa': 1.0e4, 'sensor.noise_p2_pa': 1.0e4,
        'sensor.quant_p1_pa': 2.0e3, 'sensor.quant_p2_pa': 2.0e3, 'sensor.seed': 11}
"""config/campaigns/realistic.yaml's 'good industrial' grade."""


# The closed-loop claims (5 s runs) on the compiled core in the quick run (equal to simulate()
# to 1e-9 on every trace field, fault classes included: test_batch.py) and on the reference
# simulate() as well in the full suite (conftest.BOTH_CORES).
both_cores = pytest.mark.parametrize('core', BOTH_CORES)
_RUNS: dict = {}


def run(core, scenarios_dir, **fault):
    """(trace, metrics) of 5 s of Case 2 with ``fault`` at 3 s, once per core and fault in
    this module (the tests only read it)."""
    key = (core.__name__, tuple(sorted(fault.items())))
    if key not in _RUNS:
        over = dict(GOOD, **{'sim.duration_s': 5.0, 'fault.t_f_s': 3.0, 'fault.ct': 0.0,
                             'fault.mu': 10.0})
        over.update({f'fault.{k}': v for k, v in fault.items()})
        _RUNS[key] = core(load_scenario(scenarios_dir / 'case2.yaml', over))
    return _RUNS[key]


def model(scenarios_dir):
    return iso.model_for_scenario(load_scenario(scenarios_dir / 'case2.yaml'))


# --- signatures -------------------------------------------------------------------------------
def test_internal_leak_moves_flow_between_chambers_external_leaks_from_one(scenarios_dir):
    im = model(scenarios_dir)
    r = iso.flow_regressors(im, 0.003, 4.0e6, 2.5e6)
    leak, ext_a, ext_b = r[2:4], r[4:6], r[6:8]
    assert leak[0] == -leak[1] == pytest.approx(-math.sqrt(1.5e6))   # -sgn(P_L) sqrt|P_L|
    assert ext_a[1] == 0.0 and ext_a[0] == pytest.approx(-math.sqrt(4.0e6 - im.pr))
    assert ext_b[0] == 0.0 and ext_b[1] == pytest.approx(-math.sqrt(2.5e6 - im.pr))
    # the sign of the leak signature follows P_L, not the spool
    assert iso.flow_regressors(im, -0.003, 4.0e6, 2.5e6)[2:4] == leak


def test_supply_drop_starves_the_supplied_edge_valve_gain_scales_both(scenarios_dir):
    im = model(scenarios_dir)
    fwd = iso.flow_regressors(im, 0.003, 4.0e6, 2.5e6)
    back = iso.flow_regressors(im, -0.003, 4.0e6, 2.5e6)
    q1, q2 = fwd[0], fwd[1]
    assert fwd[8] < 0.0 and fwd[9] == 0.0            # x_v > 0: chamber 1 is supplied
    assert back[8] == 0.0 and back[9] < 0.0          # x_v < 0: chamber 2 is supplied
    assert fwd[10:12] == (q1, -q2) and q1 > 0.0 and q2 > 0.0
    assert back[10] < 0.0 and back[11] > 0.0         # both edges, sign of the spool


@both_cores
def test_healthy_relations_vanish_on_the_true_state(core, scenarios_dir):
    s = load_scenario(scenarios_dir / 'case2.yaml', {'sim.duration_s': 3.0, 'fault.ct': 0.0})
    trace, _ = core(s)
    im = iso.model_for_scenario(s)
    st = iso.initial_isolation_state()
    for k in range(len(trace['t_s'])):
        iso.isolation_update(im, st, trace['t_s'][k], trace['y_m'][k], trace['v_mps'][k],
                             trace['p1_pa'][k], trace['p2_pa'][k], trace['xv_a'][k])
    ev = iso.evidence(im, st)
    assert ev['class'] == 'none'
    assert ev['flow']['rms_residual_lpm'] < 0.05        # vs ~10 L/min of valve flow
    assert abs(ev['force']['offset_n']) < 2.0


# --- decisions of the closed loop -------------------------------------------------------------
@pytest.mark.parametrize('fault,expected', [
    ({}, 'none'),
    ({'ct': 6e-8}, 'internal_leak'),
    ({'ext_leak_a_ct': 2e-8}, 'external_leak_a'),
    ({'ext_leak_b_ct': 2e-8}, 'external_leak_b'),
    ({'supply_drop_pa': 1.5e6}, 'supply_drop'),
    ({'p1_bias_pa': 2e5}, 'p1_bias'),
    ({'p2_bias_pa': 2e5}, 'p2_bias'),
    ({'friction_scale': 3.0}, 'friction'),
    ({'valve_gain_scale': 0.6}, 'valve_gain'),
])
@both_cores
def test_each_fault_class_is_isolated_as_itself(core, scenarios_dir, fault, expected):
    trace, m = run(core, scenarios_dir, **fault)
    assert m['true_fault_class'] == expected
    assert m['isolated_class'] == expected
    if expected != 'none':
        assert 3.0 < m['isolation_time_s'] < 4.5
    assert iso.CLASSES[int(trace['fault_class'][-1])] == expected


@both_cores
def test_bias_and_friction_are_reported_although_i_m_never_rises(core, scenarios_dir):
    for fault in ({'p1_bias_pa': 2e5}, {'friction_scale': 3.0}):
        trace, m = run(core, scenarios_dir, **fault)
        assert m['first_detection_s'] is None          # the performance test saw nothing
        assert m['isolated_class'] != 'none'


@both_cores
def test_internal_leak_vs_valve_gain_loss_the_hard_pair(core, scenarios_dir):
    """Both raise I_m and both look like r1 = -r2; the paper's FTC reads both as a leak. Only
    the shape tells them apart: the RSS ratio between the two hypotheses."""
    _, leak = run(core, scenarios_dir, ct=6e-8)
    _, gain = run(core, scenarios_dir, valve_gain_scale=0.6)
    assert leak['first_detection_s'] is not None and gain['first_detection_s'] is not None
    assert (leak['isolated_class'], gain['isolated_class']) == ('internal_leak', 'valve_gain')
    assert leak['detection_to_isolation_s'] < 1.0 and gain['detection_to_isolation_s'] < 1.0


@both_cores
def test_evidence_names_residuals_sizes_and_thresholds(core, scenarios_dir):
    s = load_scenario(scenarios_dir / 'case2.yaml', dict(GOOD, **{
        'sim.duration_s': 5.0, 'fault.t_f_s': 3.0, 'fault.mu': 10.0, 'fault.ct': 0.0,
        'fault.p1_bias_pa': 2e5}))
    trace, _ = core(s)
    im = iso.model_for_scenario(s)
    st = iso.initial_isolation_state()
    for k in range(len(trace['t_s'])):
        iso.isolation_update(im, st, trace['t_s'][k], trace['y_m'][k], trace['v_mps'][k],
                             trace['p1_pa'][k], trace['p2_pa'][k], trace['xv_a'][k])
    ev = iso.evidence(im, st)
    json.dumps(ev)                                       # JSON-ready
    assert ev['class'] == 'p1_bias'
    assert ev['fault_size']['p1_bias_pa'] == pytest.approx(2e5, rel=0.1)
    f = ev['force']
    assert abs(f['offset_n']) > f['min_force_offset_n']  # A1 b = 38 N > 12 N
    assert f['offset_n'] == pytest.approx(s.plant.a1_m2 * 2e5, rel=0.1)
    assert f['bias_fit_p1'] > im.min_bias_fit > f['bias_fit_p2']
    assert 0.0 <= ev['confidence'] <= 1.0
    assert set(ev['flow']['hypotheses']) == set(iso.FLOW_HYPOTHESES)


def test_cavitation_samples_are_counted_and_left_out(scenarios_dir):
    im = model(scenarios_dir)
    st = iso.initial_isolation_state()
    for k in range(2000):
        iso.isolation_update(im, st, k * 1e-3, 0.0, 0.0, im.pr + 10.0, 3e6, 0.0)
    assert iso.evidence(im, st)['cavitation_samples'] == 2000
    assert st[iso.SUM_W] == 0.0                       # nothing entered the fit


# --- the FTC policy -------------------------------------------------------------------------
def test_adaptation_flag_policy():
    assert iso.adaptation_flag(True, iso.INTERNAL_LEAK)
    assert iso.adaptation_flag(True, iso.NONE)          # not isolated yet: (47) as in the paper
    assert iso.adaptation_flag(True, iso.UNKNOWN)       # undecided: never withheld (issue 29)
    for code in range(len(iso.CLASSES)):
        assert not iso.adaptation_flag(False, code)
        if code not in (iso.NONE, iso.INTERNAL_LEAK, iso.UNKNOWN):
            assert not iso.adaptation_flag(True, code)


@both_cores
def test_ftc_holds_theta_hat_once_another_class_is_isolated(core, scenarios_dir):
    trace, m = run(core, scenarios_dir, valve_gain_scale=0.6)
    t, th, act = trace['t_s'], trace['theta_hat'], trace['ftc_active'] > 0.5
    iso_k = int(np.searchsorted(t, m['isolation_time_s']))
    assert act[:iso_k + 1].any()                       # adapted between detection and isolation
    assert not act[iso_k + 2:].any()                   # then held
    assert np.all(th[iso_k + 2:] == th[iso_k + 2])
    trace_l, m_l = run(core, scenarios_dir, ct=6e-8)
    k = int(np.searchsorted(trace_l['t_s'], m_l['isolation_time_s']))
    assert (trace_l['ftc_active'][k + 2:] > 0.5).all()  # an internal leak: adapting on
    assert m_l['theta_hat_final'] == pytest.approx(6e-8, rel=0.2)


# --- per-run summary --------------------------------------------------------------------------
def test_summary_true_class_and_isolation_time():
    t = np.arange(10) * 0.5
    chunk = {'t_s': t, 'fault_class': np.array([0, 0, 0, 8, 8, 9, 1, 1, 1, 1], float),
             'i_m': np.array([0, 0, 1, 1, 1, 1, 1, 1, 1, 1], float),
             'eta': np.array([0, 0.5, 1, 1, 1, 1, 1, 1, 1, 1], float),
             'ct_true': np.full(10, 1e-7), 'valve_gain_scale': np.ones(10)}
    s = iso.IsolationSummary()
    s.add({k: v[:4] for k, v in chunk.items()})
    s.add({k: v[4:] for k, v in chunk.items()})
    r = s.result()
    assert r == {'true_fault_class': 'internal_leak', 'isolated_class': 'internal_leak',
                 'isolation_time_s': 3.0, 'first_isolation_s': 1.5,
                 'detection_to_isolation_s': 2.0}
    assert iso.true_fault_class({'eta': 0.0, 'ct_true': 1e-7}) == 'none'
    assert iso.true_fault_class({'eta': 1.0, 'ct_true': 1e-7, 'p1_bias_pa': 1e5}) == 'multiple'


@both_cores
def test_paper_policy_reports_a_phantom_leak_for_a_valve_gain_loss(core, scenarios_dir):
    """design.adapt_on: detection is (47) as written: the gain loss is still isolated, but
    theta_hat keeps adapting and the FTC's leak figure reports a leak that does not exist."""
    over = dict(GOOD, **{'sim.duration_s': 5.0, 'fault.t_f_s': 3.0, 'fault.ct': 0.0,
                         'fault.mu': 10.0, 'fault.valve_gain_scale': 0.6})
    held = core(load_scenario(scenarios_dir / 'case2.yaml', over))[1]
    paper = core(load_scenario(scenarios_dir / 'case2.yaml',
                                   dict(over, **{'design.adapt_on': 'detection'})))
    trace, m = paper
    assert m['isolated_class'] == held['isolated_class'] == 'valve_gain'
    assert m['theta_hat_final'] > 1.3 * held['theta_hat_final'] > 0.0
    k = int(np.searchsorted(trace['t_s'], m['isolation_time_s']))
    assert (trace['ftc_active'][k + 2:] > 0.5).all()


def _summary_row_by_row(chunks):
    """IsolationSummary's change rule read one row at a time (its definition)."""
    last = since = first = None
    for t, codes in chunks:
        for k in range(len(codes)):
            if not math.isfinite(codes[k]):
                continue
            c = int(codes[k])
            if c != last:
                last, since = c, t[k]
                if c != iso.NONE and first is None:
                    first = t[k]
    return last, since, first


@given(chunks=hst.lists(hst.lists(hst.sampled_from(
    [0.0, 1.0, 2.0, 9.0, 0.4, -0.4, 1.7, math.nan, math.inf, 1e300]), max_size=12), max_size=4))
@settings(max_examples=300, deadline=None)
def test_isolation_summary_reads_the_codes_like_a_row_by_row_loop(chunks):
    """The summary finds the code changes with numpy (no Python step per row: a 20 s run has
    20,000 rows); same last code, time and first isolation as the row-by-row rule."""
    summary = iso.IsolationSummary()
    rows, n = [], 0
    for codes in chunks:
        t = [0.001 * (n + k) for k in range(len(codes))]
        n += len(codes)
        rows.append((t, codes))
        summary.add({'t_s': np.array(t), 'fault_class': np.array(codes, dtype=float)})
    last, since, first = _summary_row_by_row(rows)
    assert (summary.last_code, summary.since, summary.first_isolation) == (last, since, first)
