"""The loads every real actuator carries (issue 29 item 1): a constant or slowly varying external
force within the robust design's bound delta_d (``design.delta_d_n``, 100 N) is part of the
healthy model - estimated, shown in the evidence, never a fault and never ``unknown`` - and
every fault class is isolated under it; a load beyond the bound may be ``unknown``, but an
undecided class never withholds the adaptation (47) from a leak, and the FTC under a load
within the bound does at least as well as the paper's policy (docs/isolation.md, "Loads")."""
from pathlib import Path

import numpy as np
import pytest

from hydro_ftc.campaign.expand import build_scenarios, expand
from hydro_ftc.campaign.spec import load_spec
from hydro_ftc.core import isolation as iso
from hydro_ftc.core.params import load_scenario

from conftest import BOTH_CORES
from test_isolation_policy import classes_seen, final_evidence, scenario

both_cores = pytest.mark.parametrize('core', BOTH_CORES)
CAMPAIGNS = Path(__file__).resolve().parent.parent / 'config' / 'campaigns'


def test_the_loads_campaign_crosses_loads_classes_and_sensor_grades():
    """config/campaigns/isolation_loads.yaml (docs/isolation.md, "Loads"): loads of both signs
    up to the bound delta_d and none, x fault-free and every fault class, x the three sensor
    grades of realistic.yaml; the isolation specs carry loads of both signs as well."""
    spec = load_spec(CAMPAIGNS / 'isolation_loads.yaml')
    runs = expand(spec)
    cells = {(r.label.split(' / ')[0], r.values.get('plant.fe_n', 0.0)) for r in runs}
    loads = sorted({fe for _, fe in cells})
    assert min(loads) == -100.0 and max(loads) == 100.0 and 0.0 in loads
    assert {g for g, _ in cells} == {'lab', 'good', 'basic'}
    noise = {g: {r.values['sensor.noise_p1_pa'] for r in runs if r.label.startswith(g + ' /')}
             for g in ('lab', 'good', 'basic')}
    assert all(len(v) == 1 for v in noise.values())                 # one grade per label
    assert len({v.pop() for v in noise.values()}) == 3               # three distinct grades
    for _, fe in cells:                  # every grade under every load
        assert all((g2, fe) in cells for g2 in ('lab', 'good', 'basic'))
    classes = {iso.true_fault_class({**_truth(scen), 'eta': 1.0})
               for scen in build_scenarios(spec, runs)}
    assert classes == set(iso.CLASSES) - {'unknown'}
    for name in ('isolation', 'isolation_basic', 'isolation_holdout'):
        spec = load_spec(CAMPAIGNS / f'{name}.yaml')
        fe = {r.values.get('plant.fe_n', 0.0) for r in expand(spec)}
        assert min(fe) < -50.0 and max(fe) > 50.0 and max(abs(x) for x in fe) <= 100.0, name


def _truth(scen):
    f = scen.fault
    return {'ct_true': f.ct, 'ext_leak_a_ct': f.ext_leak_a_ct, 'ext_leak_b_ct': f.ext_leak_b_ct,
            'supply_drop_pa': f.supply_drop_pa, 'p1_bias_pa': f.p1_bias_pa,
            'p2_bias_pa': f.p2_bias_pa, 'friction_scale': f.friction_scale,
            'valve_gain_scale': f.valve_gain_scale}


@both_cores
@pytest.mark.parametrize('load', [
    {'plant__fe_n': -100.0}, {'plant__fe_n': -50.0}, {'plant__fe_n': 20.0},
    {'plant__fe_n': 90.0}, {'plant__fe_n': 100.0},
    {'plant__fe_amp_n': 60.0, 'plant__fe_freq_hz': 0.2},            # slowly varying
    {'plant__fe_n': -40.0, 'plant__fe_amp_n': 50.0, 'plant__fe_freq_hz': 0.1},
])
def test_a_load_within_the_bound_is_the_healthy_model_and_estimated(core, scenarios_dir, load):
    """A healthy actuator under a load of either sign up to delta_d: the decision is ``none``
    at every sample (never unknown, never a fault on the way), and the evidence gives the load
    the stage estimated (a constant load to within 5 N), within the bound."""
    s = scenario(scenarios_dir, **load)
    trace, m = core(s)
    assert classes_seen(trace) == ['none'] and m['isolated_class'] == 'none'
    ev = final_evidence(s, trace)
    assert ev['class'] == 'none' and ev['force']['load_bound_n'] == 100.0
    if 'plant__fe_amp_n' not in load:
        assert ev['force']['load_within_bound'] is True
        assert ev['force']['load_n'] == pytest.approx(load['plant__fe_n'], abs=5.0)
    else:   # a varying load: the force fit restarts where it turns (then None until re-fit)
        assert ev['force']['load_within_bound'] in (True, None)
    if ev['force']['load_n'] is not None and abs(ev['force']['load_n']) >= 12.0:
        assert 'within the design bound' in ev['explanation']
    assert 0.0 <= ev['confidence'] <= 1.0


@pytest.mark.parametrize('fault, fe, cls', [
    ({'fault__ct': 6e-8}, -90.0, 'internal_leak'),
    ({'fault__ct': 6e-8}, 50.0, 'internal_leak'),
    ({'fault__ext_leak_a_ct': 3e-8}, -90.0, 'external_leak_a'),
    ({'fault__ext_leak_b_ct': 6e-8}, 50.0, 'external_leak_b'),
    ({'fault__supply_drop_pa': 3e6}, 90.0, 'supply_drop'),
    ({'fault__valve_gain_scale': 0.6}, -50.0, 'valve_gain'),
    ({'fault__p1_bias_pa': 2e5}, 50.0, 'p1_bias'),
    ({'fault__p2_bias_pa': -2e5}, -50.0, 'p2_bias'),
    ({'fault__friction_scale': 3.0}, 50.0, 'friction'),
])
@both_cores
def test_every_fault_class_is_isolated_under_a_load(core, scenarios_dir, fault, fe, cls):
    """Each class under a constant load within the bound: isolated as itself, never unknown on
    the way; a pressure bias's size is the offset less the load, and the load is the rest."""
    s = scenario(scenarios_dir, plant__fe_n=fe, **fault)
    trace, m = core(s)
    assert m['isolated_class'] == cls
    assert 'unknown' not in classes_seen(trace)
    ev = final_evidence(s, trace)
    assert ev['class'] == cls
    if cls in ('p1_bias', 'p2_bias'):
        key = f'fault__{cls}_pa'
        assert ev['fault_size'][f'{cls}_pa'] == pytest.approx(fault[key], rel=0.1)
        assert ev['force']['load_n'] == pytest.approx(fe, abs=10.0)


@both_cores
@pytest.mark.parametrize('fe', [-100.0, -50.0, 50.0, 100.0])
def test_ftc_under_a_load_within_the_bound_does_as_well_as_the_papers_policy(core, scenarios_dir,
                                                                            fe):
    """Case 2's leak (C_t 1e-7 at 6 s) under a constant load: the default policy
    (``design.adapt_on: internal_leak``) isolates the leak, adapts theta_hat to C_t and tracks
    at least as well as the paper's (``detection``) - before issue 29 it held theta_hat at 0
    (rms z1 over the last 5 s 11.08 mm at 50 N against 2.86 mm)."""
    runs = {pol: core(load_scenario(scenarios_dir / 'case2.yaml',
                                    {'sim.duration_s': 14.0, 'plant.fe_n': fe,
                                     'design.adapt_on': pol}))
            for pol in ('internal_leak', 'detection')}
    (_, m), (_, paper) = runs['internal_leak'], runs['detection']
    assert m['isolated_class'] == 'internal_leak'
    assert m['theta_hat_final'] == pytest.approx(1.0e-7, rel=0.1)
    assert m['rms_z1_m_last5'] <= paper['rms_z1_m_last5'] * 1.001


@both_cores
def test_an_undecided_class_never_withholds_the_adaptation_from_a_leak(core, scenarios_dir):
    """A leak under a 500 N load step (beyond the bound: ``unknown``) and a leak with a
    valve-gain loss (two faults: ``unknown``): theta_hat adapts while I_m = 1 as in the
    paper's policy, the same run sample for sample."""
    for extra in ({'plant.fe_step_n': 500.0, 'plant.fe_step_t_s': 4.0},
                  {'fault.valve_gain_scale': 0.6, 'fault.t_f_s': 4.0, 'sim.duration_s': 8.0}):
        runs = {pol: core(load_scenario(scenarios_dir / 'case2.yaml',
                                        {'sim.duration_s': 12.0, 'design.adapt_on': pol,
                                         **extra}))
                for pol in ('internal_leak', 'detection')}
        (trace, m), (paper_trace, paper) = runs['internal_leak'], runs['detection']
        assert m['isolated_class'] == 'unknown'
        assert m['theta_hat_final'] > 0.0
        assert (trace['ftc_active'] > 0.5).any()
        assert np.array_equal(trace['theta_hat'], paper_trace['theta_hat'])
        assert m['rms_z1_m_last5'] == pytest.approx(paper['rms_z1_m_last5'], rel=1e-12)


@both_cores
def test_a_load_beyond_the_bound_is_unknown_with_its_force(core, scenarios_dir):
    """A constant 250 N load (2.5 delta_d) is outside the healthy model: ``unknown``, with
    the load in the evidence and the reason."""
    s = scenario(scenarios_dir, plant__fe_n=250.0)
    trace, m = core(s)
    assert m['isolated_class'] == 'unknown'
    ev = final_evidence(s, trace)
    assert ev['force']['load_n'] == pytest.approx(250.0, abs=10.0)
    assert ev['force']['load_within_bound'] is False
    assert 'beyond the load bound' in ev['explanation']
    assert iso.adaptation_flag(True, iso.CLASS_CODE[ev['class']])


@pytest.mark.parametrize('over', [
    {'fault__p2_bias_pa': -4e5, 'plant__fe_n': -100.0},     # the bias under a load (flows)
    {'fault__ct': 6e-8, 'plant__fe_n': 100.0},
    {'plant__fe_n': 250.0},                                   # beyond the bound: unknown
])
def test_the_compiled_stage_decides_like_the_scalar_one_under_loads(scenarios_dir, over):
    """offset_source and the load rules in the compiled stage (hydro_ftc/core/batch.py) and
    the scalar one, over the same measured samples: the same decision at every sample and the
    same state to 1e-9."""
    from hydro_ftc.core.batch import compiled_core, simulate_compiled
    s = scenario(scenarios_dir, **over)
    trace, _ = simulate_compiled(s)
    update = compiled_core()['isolation_update']
    im = iso.model_for_scenario(s)
    a, b = iso.initial_isolation_state(), iso.initial_isolation_state()
    for k in range(len(trace['t_s'])):
        args = tuple(trace[f][k] for f in ('t_s', 'y_m', 'v_mps', 'p1_pa', 'p2_pa', 'xv_a'))
        assert iso.isolation_update(im, a, *args) == update(im, b, *args) \
            == int(trace['fault_class'][k]), k
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-300)
