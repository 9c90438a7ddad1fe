"""What the isolation stage reports outside its single-fault classes (an unknown load, two
faults at once), what the FTC does for every class that is not an internal leak, and the
paper's policy (docs/isolation.md, issue 17)."""
import math

import numpy as np
import pytest

from hydro_ftc.core import isolation as iso
from hydro_ftc.core.params import load_scenario

from conftest import BOTH_CORES
from test_isolation import GOOD

# Each claim is an 8-20 s run: on the compiled core in the quick run (equal to simulate() to
# 1e-9 on every trace field, fault classes included: test_batch.py), on the reference
# simulate() as well in the full suite (conftest.BOTH_CORES).
pytestmark = pytest.mark.parametrize('core', BOTH_CORES)


def scenario(scenarios_dir, base='case2.yaml', **over):
    values = dict(GOOD, **{'sim.duration_s': 8.0, 'fault.t_f_s': 4.0, 'fault.ct': 0.0,
                           'fault.mu': 10.0})
    values.update({k.replace('__', '.'): v for k, v in over.items()})
    return load_scenario(scenarios_dir / base, values)


def classes_seen(trace):
    """The sequence of decisions over the run, repeats removed."""
    seen = []
    for c in trace['fault_class']:
        name = iso.CLASSES[int(c)]
        if not seen or seen[-1] != name:
            seen.append(name)
    return seen


def final_evidence(s, trace):
    im = iso.model_for_scenario(s)
    st = iso.initial_isolation_state()
    for k in range(len(trace['t_s'])):
        iso.isolation_update(im, st, trace['t_s'][k], trace['y_m'][k], trace['v_mps'][k],
                             trace['p1_pa'][k], trace['p2_pa'][k], trace['xv_a'][k])
    return iso.evidence(im, st)


# --- an external force the design model does not have ------------------------------------------
def test_an_unknown_load_step_is_reported_unknown_with_its_force(core, scenarios_dir):
    """A 500 N load step is no fault class: its force offset (like a 2.6 MPa bias in the force
    balance) is not confirmed by the flows, so the stage says unknown - never a bias, never a
    friction change on the way - and the evidence gives the force."""
    s = scenario(scenarios_dir, plant__fe_step_n=500.0, plant__fe_step_t_s=4.0)
    trace, m = core(s)
    assert classes_seen(trace) == ['none', 'unknown']
    assert m['isolated_class'] == 'unknown'
    ev = final_evidence(s, trace)
    assert ev['class'] == 'unknown'
    assert ev['force']['offset_n'] == pytest.approx(500.0, rel=0.05)
    assert max(ev['force']['bias_fit_p1'], ev['force']['bias_fit_p2']) < 0.3
    assert 'force the model does not have' in ev['explanation']
    assert not (trace['ftc_active'] > 0.5).any()       # I_m never rose: theta_hat stays 0


KEY_CLASS = {'fault__ct': 'internal_leak', 'fault__valve_gain_scale': 'valve_gain',
             'fault__supply_drop_pa': 'supply_drop', 'fault__ext_leak_b_ct': 'external_leak_b'}


# --- two faults at once ------------------------------------------------------------------------
@pytest.mark.parametrize('faults, reason', [
    ({'fault__ct': 6e-8, 'fault__valve_gain_scale': 0.6}, 'two faults at once'),
    ({'fault__ct': 6e-8, 'fault__ext_leak_b_ct': 3e-8}, 'unknown: '),
    ({'fault__supply_drop_pa': 2e6, 'fault__valve_gain_scale': 0.6}, 'two faults at once'),
    ({'fault__ct': 6e-8, 'fault__friction_scale': 3.0}, 'different faults'),
    # a P1 bias of 8e5 Pa: 152 N in the force balance, beyond the load bound delta_d
    # (a bias within it that the flows cannot confirm beside a leak reads as a load: Limits)
    ({'fault__ext_leak_a_ct': 3e-8, 'fault__p1_bias_pa': 8e5}, 'force the model does not'),
    ({'fault__p2_bias_pa': -2e5, 'fault__friction_scale': 3.0}, 'friction leaves no offset'),
])
def test_two_simultaneous_faults_end_unknown_with_the_reason(core, scenarios_dir, faults,
                                                             reason):
    s = scenario(scenarios_dir, **faults)
    trace, m = core(s)
    assert m['true_fault_class'] == 'multiple'
    assert m['isolated_class'] == 'unknown'
    ev = final_evidence(s, trace)
    assert ev['class'] == 'unknown' and reason in ev['explanation']
    if 'two faults at once' in reason:                 # the pair fit names both classes
        pair = ev['flow']['best_pair']
        assert set(pair['classes']) == {KEY_CLASS[k] for k in faults}
        assert pair['explained'] > ev['flow']['explained_best']


# --- the FTC policy for the classes that are not an internal leak ---------------------------
@pytest.mark.parametrize('fault', [
    {'fault__ext_leak_a_ct': 3e-8}, {'fault__ext_leak_b_ct': 6e-8},
    {'fault__supply_drop_pa': 3e6}, {'fault__valve_gain_scale': 0.6},
    {'fault__p1_bias_pa': 2e5}, {'fault__p2_bias_pa': -2e5}, {'fault__friction_scale': 3.0},
])
def test_theta_hat_is_held_for_every_other_class_and_its_figure_is_the_compensation(
        core, scenarios_dir, fault):
    """design.adapt_on: internal_leak. From the sample after the decision on, (47) is off:
    theta_hat is constant, and leak_lpm_est is theta_hat sqrt|P_L| - the equivalent internal
    leak the controller still compensates, not a leak (the plant's true internal leak flow is
    0 unless an internal leak is one of the faults). Biases and friction never raise I_m:
    theta_hat stays 0 and the figure 0 L/min."""
    s = scenario(scenarios_dir, **fault)
    trace, m = core(s)
    assert m['isolated_class'] not in ('none', 'internal_leak')
    t, th, act = trace['t_s'], trace['theta_hat'], trace['ftc_active'] > 0.5
    k = int(np.searchsorted(t, m['isolation_time_s']))
    assert not act[k + 1:].any()
    assert np.all(th[k + 1:] == th[k + 1])
    pl = trace['p1_pa'] - trace['p2_pa']                # the measured P_L the controller uses
    assert trace['leak_lpm_est'][k + 1:] == pytest.approx(
        th[k + 1:] * np.sqrt(np.abs(pl[k + 1:])) * 6.0e4, rel=1e-6, abs=1e-9)
    if 'fault__ct' not in fault:
        assert np.allclose(trace['fault_leak_lpm'], 0.0)  # there is no internal leak at all
    if m['first_detection_s'] is None:
        assert np.all(th == 0.0) and np.all(trace['leak_lpm_est'] == 0.0)


# --- the paper's policy still reproduces Case 1 and Case 2 --------------------------------------
@pytest.mark.parametrize('case, detected, ct', [('case1', (6.0, 6.05), None),
                                                ('case2', (6.62, 6.64), 1.0e-7)])
def test_adapt_on_detection_reproduces_the_paper_cases(core, scenarios_dir, case, detected, ct):
    """design.adapt_on: detection is (47) as written: first detection 6.0x s (Case 1) and
    6.631 s (Case 2, README), theta_hat -> C_t; for an internal leak the default policy gives
    the same run (the isolation names the leak, adaptation never stops)."""
    paper = core(load_scenario(scenarios_dir / f'{case}.yaml',
                                   {'design.adapt_on': 'detection'}))
    default = core(load_scenario(scenarios_dir / f'{case}.yaml'))
    for _trace, m in (paper, default):
        assert detected[0] <= m['first_detection_s'] <= detected[1]
        assert m['isolated_class'] == 'internal_leak'
    if ct is not None:           # Case 1 saturates u: (47) winds theta_hat up (reproduction.md)
        assert paper[1]['theta_hat_final'] == pytest.approx(ct, rel=0.1)
    else:
        assert paper[1]['theta_hat_final'] >= 4.5e-7
    assert default[1]['theta_hat_final'] == pytest.approx(paper[1]['theta_hat_final'],
                                                          rel=1e-3)
    assert math.isclose(paper[1]['first_detection_s'], default[1]['first_detection_s'])
