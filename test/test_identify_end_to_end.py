"""Issue 31's honest end-to-end check, offline: the project's own plant with Table 1 moved by
up to +-30 % (test_identify.MOVED) and sensor noise, published by a stand-in driver on
JointState / FluidPressure / Float64 topics (test/driver_bag.py, bags written ROS-free);
identify -> design-threshold --from-bag -> replay --map, each through its command line. The
long fault-free claim (10 min) runs on the compiled core with the calibrated file (the
detector in the loop); the 2 L/min leak is replayed from its driver bag. The same with Table
1's numbers shows what the identification buys. Figures: docs/identification.md."""
import json

import numpy as np
import pytest

from analysis_helpers import cli
from driver_bag import EXAMPLE_MAP, write_driver_bag
from hydro_ftc.core.batch import simulate_compiled
from hydro_ftc.core.params import load_scenario
from test_identify import EXCITATION, MOVED, NOISE

pytestmark = pytest.mark.slow
LEAK_LPM = 2.0
ONSET_S = 5.0


def on_truth(model, extra):
    """The scenario of the true (moved) plant run by the controller and detector of ``model``:
    plant = the truth, the design model = the file's numbers (mismatch.* = file / truth - 1,
    its A_f and thresholds as they are)."""
    m = load_scenario(model)
    mm = {'mismatch.m': m.plant.m_kg / MOVED['plant.m_kg'] - 1,
          'mismatch.b': m.plant.b_nspm / MOVED['plant.b_nspm'] - 1,
          'mismatch.beta_e': m.plant.beta_e_pa / MOVED['plant.beta_e_pa'] - 1,
          'mismatch.cl': m.plant.cl_m3ps_pa / MOVED['plant.cl_m3ps_pa'] - 1,
          'mismatch.kq': m.plant.kq / MOVED['plant.kq'] - 1}
    return load_scenario(model, {**MOVED, 'plant.fe_n': 0.0, **mm, **NOISE, **extra})


def calibrated(model, tmp_path, tag):
    """design-threshold --from-bag on 60 s fault-free of ``model``'s loop on the truth."""
    tr, _ = simulate_compiled(on_truth(model, {'sim.duration_s': 60.0, 'sensor.seed': 4}))
    bag = write_driver_bag(tmp_path / f'fault_free_{tag}', tr)
    out = tmp_path / f'calibrated_{tag}.yaml'
    res = cli(['design-threshold', '--from-bag', str(bag), '--map', str(EXAMPLE_MAP),
               '--params', str(model), '--out', str(out)])
    assert res.returncode == 0, res.stderr
    return out


def ten_minutes_alarm_s(model):
    tr, m = simulate_compiled(on_truth(model, {'sim.duration_s': 600.0, 'sensor.seed': 5}))
    return float(tr['i_m'].sum() * 1e-3), m['first_detection_s']


def leak_delay(model, ct, tmp_path, tag):
    """replay --map of the 2 L/min leak's driver bag: (delay, alarm before the onset)."""
    tr, m = simulate_compiled(on_truth(model, {'sim.duration_s': 8.0, 'sensor.seed': 6,
                                               'fault.ct': ct, 'fault.t_f_s': ONSET_S,
                                               'fault.mu': 10.0}))
    assert m['max_fault_leak_flow_lpm'] == pytest.approx(LEAK_LPM, rel=0.05)
    bag = write_driver_bag(tmp_path / f'leak_{tag}', tr)
    res = cli(['replay', str(bag), '--map', str(EXAMPLE_MAP), '--params', str(model),
               '--fault-at', str(ONSET_S), '--json', str(tmp_path / f'leak_{tag}.json')])
    assert res.returncode == 0, res.stderr
    got = json.loads((tmp_path / f'leak_{tag}.json').read_text())
    # the replay decides as the detector in the loop did
    first = tr['t_s'][np.argmax(tr['i_m'] > 0.5)] if tr['i_m'].any() else None
    assert got['first_alarm_s'] == (pytest.approx(first, abs=1e-9) if first is not None
                                    else None)
    return got['detection_delay_s'], got['alarm_time_before_fault_s']


def test_identify_calibrate_replay_on_a_moved_plant_and_what_table_1_would_give(tmp_path):
    from hydro_ftc.campaign.design_threshold import calibrate_ct
    # 1. record the excitation scenario, identify
    s = load_scenario(EXCITATION, {**MOVED, **NOISE, 'sim.duration_s': 20.0})
    tr, _ = simulate_compiled(s)
    exc = write_driver_bag(tmp_path / 'excitation', tr)
    ident = tmp_path / 'identified.yaml'
    res = cli(['identify', str(exc), '--map', str(EXAMPLE_MAP), '--params', EXCITATION,
               '--out', str(ident)])
    assert res.returncode == 0, res.stderr
    got = load_scenario(ident).plant
    print('identified, error against the truth: ' + ', '.join(
        f'{k} {100 * (getattr(got, k.split(".")[1]) / MOVED[k] - 1):+.1f} %' for k in MOVED))
    for key, tol in (('plant.m_kg', 0.05), ('plant.beta_e_pa', 0.05), ('plant.kq', 0.05),
                     ('plant.b_nspm', 0.25), ('plant.fc_n', 0.25), ('plant.cl_m3ps_pa', 0.25)):
        assert abs(getattr(got, key.split('.')[1]) / MOVED[key] - 1) <= tol, key
    # 2. thresholds from a fault-free recording of the identified loop
    cal = calibrated(ident, tmp_path, 'identified')
    # 3. no false alarm in 10 min fault-free
    alarm_s, first = ten_minutes_alarm_s(cal)
    assert alarm_s == 0.0 and first is None
    # 4. a 2 L/min leak detected within 1 s, replayed from the driver's bag
    ct, leak, _ = calibrate_ct(LEAK_LPM, {**MOVED, 'sim.duration_s': 8.0, 'fault.t_f_s': ONSET_S,
                                          'fault.mu': 10.0}, str(cal))
    delay, before = leak_delay(cal, ct, tmp_path, 'identified')
    c = load_scenario(cal)
    print(f'identified + calibrated (eps3 {c.design.eps3:g}, persistence '
          f'{c.detector.persistence_s:g} s): 10 min fault-free alarm {alarm_s:g} s; '
          f'{LEAK_LPM:g} L/min (C_t {ct:.4g}) detected after {delay:.3f} s')
    assert before == 0.0 and delay is not None and delay <= 1.0, delay
    # 5. Table 1's numbers: the same remedies and thresholds -> false alarms nearly always;
    #    calibrated on their own loop's fault-free bag -> the leak is found much later
    table1 = tmp_path / 'table1.yaml'
    table1.write_text(open(EXCITATION).read())
    alarm_t1, first_t1 = ten_minutes_alarm_s(table1)
    assert first_t1 is not None and alarm_t1 > 60.0, (alarm_t1, first_t1)
    cal_t1 = calibrated(table1, tmp_path, 'table1')
    assert ten_minutes_alarm_s(cal_t1)[0] == 0.0
    assert load_scenario(cal_t1).design.eps3 > 100 * load_scenario(cal).design.eps3
    delay_t1, before_t1 = leak_delay(cal_t1, ct, tmp_path, 'table1')
    print(f'Table 1, case2 thresholds: 10 min fault-free alarm {alarm_t1:.1f} s, first at '
          f'{first_t1:.3f} s; Table 1 calibrated (eps3 {load_scenario(cal_t1).design.eps3:g}): '
          f'leak detected after {delay_t1} s')
    assert before_t1 == 0.0
    assert delay_t1 is None or delay_t1 > 2.0 * delay, (delay_t1, delay)
