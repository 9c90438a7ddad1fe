"""Thresholds from data (issue 31 part 3): core/calibrate.py and
`hydro-ftc design-threshold --from-bag` / `replay --map` on a driver's bag."""
import math

import numpy as np
import pytest

from analysis_helpers import cli
from driver_bag import EXAMPLE_MAP, write_driver_bag
from hydro_ftc.analysis.replay import detect
from hydro_ftc.core.calibrate import (EPS3_FLOOR, calibrate, detector_margins, longest_run,
                                      min_eps3, samples_of, vr_of)
from hydro_ftc.core.engine import DetectorStage
from hydro_ftc.core.params import load_scenario

EXCITATION = 'config/scenarios/excitation.yaml'
NOISE = {'sensor.noise_p1_pa': 2e4, 'sensor.noise_p2_pa': 2e4, 'sensor.noise_v_mps': 1e-3}


def recorded(seconds=4.0, extra=None):
    from hydro_ftc.core.batch import simulate_compiled
    s = load_scenario(EXCITATION, {'sim.duration_s': seconds, **NOISE, **(extra or {})})
    tr, _ = simulate_compiled(s)
    return s, tr


def with_gaps(tr):
    keep = np.ones(len(tr['t_s']), bool)
    keep[1500:1520] = False       # a 20 ms stall: the bound restarts, no decision after it
    keep[2600] = False
    return {k: np.asarray(v)[keep] for k, v in tr.items()}


def test_the_margins_are_the_detector_stages_own_and_vr_of_any_eps_is_its_vr():
    s, tr = recorded()
    trace = with_gaps(tr)
    m = detector_margins(trace, s)
    stage = detect(DetectorStage(s), trace)
    np.testing.assert_array_equal(m.v3, stage['v3'])
    np.testing.assert_array_equal(m.vr, stage['vr'])
    np.testing.assert_array_equal(m.no_decision, stage['no_decision'] > 0.5)
    np.testing.assert_array_equal(m.i_m, stage['i_m'] > 0.5)
    assert m.restart.sum() == 2 and m.no_decision.sum() > 100
    np.testing.assert_allclose(vr_of(m, s.design.eps2 + s.design.eps3), m.vr, rtol=1e-12)
    # another eps: the detector re-run with it
    other = load_scenario(EXCITATION, {'sim.duration_s': 4.0, **NOISE, 'design.eps3': 3.0e3})
    again = detect(DetectorStage(other), trace)
    np.testing.assert_allclose(vr_of(m, other.design.eps2 + 3.0e3), again['vr'], rtol=1e-12)


def test_min_eps3_is_the_edge_of_the_alarms_at_the_margin():
    s, tr = recorded(extra={'design.eps2': 1.0e3})   # eps2 small: eps3 sets the threshold
    m = detector_margins(tr, s)
    for p in (0.0, 0.005):
        e = min_eps3(m, p, 2.0)
        assert EPS3_FLOOR < e < 1e12
        need = samples_of(p / 2.0, m.period_s)
        assert longest_run(m, (m.eps2 + e * 1.0001) / 2.0) < need
        assert longest_run(m, (m.eps2 + e * 0.999) / 2.0) >= need
    cal = calibrate(m, s.design.delta_q, margin=2.0)
    assert cal.alarms_at_choice == 0
    p = cal.choice['detector.persistence_s']
    assert longest_run(m, (m.eps2 + cal.choice['design.eps3']) / 2.0) < samples_of(p / 2.0,
                                                                                  1e-3)
    # the controller's k3s2 = delta_q^2 / (4 eps3) of the recording is kept
    assert cal.choice['design.delta_q'] ** 2 / cal.choice['design.eps3'] == pytest.approx(
        s.design.delta_q ** 2 / s.design.eps3, rel=1e-3)
    assert cal.fa_per_h_upper95 == pytest.approx(2.996 / (cal.decision_s / 3600))


def test_design_threshold_from_a_driver_bag_writes_the_calibrated_file(tmp_path):
    s, tr = recorded(6.0)
    bag = write_driver_bag(tmp_path / 'bag', tr)
    out = tmp_path / 'cal.yaml'
    args = ['design-threshold', '--from-bag', str(bag), '--map', str(EXAMPLE_MAP), '--params',
            EXCITATION, '--out', str(out), '--json', str(tmp_path / 'cal.json')]
    res = cli(args)
    assert res.returncode == 0, res.stderr
    assert 'no alarm on 6.0 s of decisions' in res.stdout and 'eps3:' in res.stdout
    cal = load_scenario(out)
    assert cal.plant.m_kg == s.plant.m_kg and cal.design.eps3 >= EPS3_FLOOR
    again = cli(args)
    assert again.returncode == 2 and 'exists; pass --force' in again.stderr
    none = cli(['design-threshold'])
    assert none.returncode == 2 and '--leak-lpm L' in none.stderr and '--from-bag' in none.stderr


def test_replay_map_decides_on_a_driver_bag_as_the_loop_did(tmp_path):
    s, tr = recorded(7.0, {'fault.ct': 1.0e-7, 'fault.t_f_s': 5.0, 'fault.mu': 10.0})
    assert tr['i_m'].any()
    bag = write_driver_bag(tmp_path / 'bag', tr)
    res = cli(['replay', str(bag), '--map', str(EXAMPLE_MAP), '--params', EXCITATION,
               '--fault-at', '5', '--json', str(tmp_path / 'r.json')])
    assert res.returncode == 0, res.stderr
    import json
    got = json.loads((tmp_path / 'r.json').read_text())
    first = float(tr['t_s'][np.argmax(tr['i_m'] > 0.5)])
    assert got['first_alarm_s'] == pytest.approx(first, abs=1e-9)
    assert got['detection_delay_s'] == pytest.approx(first - 5.0, abs=1e-9)
    assert got['alarm_time_before_fault_s'] == 0.0 and got['missing_samples'] == 0
    assert math.isclose(got['alarm_time_s'], tr['i_m'].sum() * 1e-3, abs_tol=1e-9)
    nomap = cli(['replay', str(bag), '--map', str(EXAMPLE_MAP)])
    assert nomap.returncode == 2 and '--map needs --params' in nomap.stderr


def test_design_threshold_from_a_hydro_ftc_bag(tmp_path):
    from analysis_helpers import write_run
    s, tr = recorded(4.0)
    write_run(tmp_path / 'run', s, tr)
    res = cli(['design-threshold', '--from-bag', str(tmp_path / 'run' / 'bag')])
    assert res.returncode == 0, res.stderr
    assert 'no alarm on 4.0 s of decisions' in res.stdout and 'persistence_s:' in res.stdout
