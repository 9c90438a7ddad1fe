"""Issue 31's end-to-end check, live: the adapter node between a stand-in driver process
(test/live_driver.py: the project's plant with Table 1 moved, test_identify.MOVED, and sensor
noise, on JointState / FluidPressure topics, the command taken as Float64) and the controller
and detector, all in real time at 1 kHz - the README's walk: identify (offline, from the
excitation bag, as test_identify_end_to_end.py), a live fault-free run whose driver bag
(what ``ros2 bag record`` of the driver's topics holds from the run's sample 0 on, the one the
adapter's run status names) gives the thresholds (``design-threshold --from-bag --map``), then
the live run: no alarm in its fault-free part and the 2 L/min leak detected within 1 s of the
detector's decisions. Table 1's numbers with case2's thresholds alarm in the fault-free part.
Figures:
docs/identification.md section 5.

The loop processes run under SCHED_FIFO (priority 10, the nodes' default ``rt_priority``; the
driver through ``chrt``), the probe at 5, as a real-time deployment would: without it the load
of the other processes on this shared 2-core machine decides how many ticks are skipped (a
run without it: half of them, and the probe kept 9 % of the statuses)."""
import gc
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from analysis_helpers import cli
from driver_bag import EXAMPLE_MAP
from graph_support import ROOT, Nodes, Probe, node_args, write_scenario
from hydro_ftc.core import topics
from test_identify import EXCITATION, MOVED, NOISE
from test_identify_end_to_end import LEAK_LPM

pytestmark = [pytest.mark.slow, pytest.mark.graph]
ONSET_S = 30.0
"""Live fault-free seconds of the suite's runs: 30,000 samples through the adapter in the
calibration run and as many before the leak, on a machine shared by the whole team."""
LEAK_ONSET_S = float(os.environ.get('HYDRO_FTC_LIVE_FAULT_FREE_S', ONSET_S))
"""Live fault-free seconds of the calibration run and of the leak run before the leak: 30 s in
the suite; ``HYDRO_FTC_LIVE_FAULT_FREE_S=600`` repeats the issue's 10 min fault-free claim
live (docs/identification.md, section 5) - on thresholds from a fault-free recording as long
as the claim: the 30 s one vouches for 30 s (design-threshold: "false alarms <= 398 per hour
(95 %)"), and 10 min of the live loop went past its peak V3/Vr of 0.46, to 1.05 once."""
RT = ['-p', 'rt_priority:=10']
NO_ACCELEROMETER = {'design.acceleration': 'model'}
"""The driver has no accelerometer: the controller's (33) takes the design model's
acceleration rather than the adapter's estimate (v's causal difference through a 50 Hz
low-pass, ~3 ms of lag). Offline, on the same plant and model, the two give the same V3
(p99 229 / 251); live only the model's was measured with the aligned calibration."""
FIELDS = topics.DETECTOR_STATUS_FIELDS


@pytest.fixture
def fifo_probe():
    """A probe whose threads run at SCHED_FIFO 5 (below the loop's 10), this thread restored;
    the test process's heap frozen (``gc.freeze``) while it records: its full collections -
    numba, the identification's arrays - took 190-590 ms each in a 3 min run, with the
    probe's thread at SCHED_FIFO holding a core."""
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))
    try:
        p = Probe(sample_topics=[topics.DETECTOR_STATUS], residuals=False)
    finally:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    gc.collect()
    gc.freeze()
    yield p
    gc.unfreeze()
    p.close()


@pytest.fixture(scope='module')
def identified(tmp_path_factory):
    """(identified file, C_t of a 2 L/min leak) - the offline step."""
    from hydro_ftc.campaign.design_threshold import calibrate_ct
    from hydro_ftc.core.batch import simulate_compiled
    from hydro_ftc.core.params import load_scenario
    from driver_bag import write_driver_bag
    tmp = tmp_path_factory.mktemp('models')
    tr, _ = simulate_compiled(load_scenario(EXCITATION, {**MOVED, **NOISE,
                                                         'sim.duration_s': 20.0}))
    ident = tmp / 'identified.yaml'
    res = cli(['identify', str(write_driver_bag(tmp / 'excitation', tr)), '--map',
               str(EXAMPLE_MAP), '--params', EXCITATION, '--out', str(ident)])
    assert res.returncode == 0, res.stderr
    ct, _, _ = calibrate_ct(LEAK_LPM, {**MOVED, 'sim.duration_s': 8.0, 'fault.t_f_s': 5.0,
                                       'fault.mu': 10.0}, str(ident))
    return ident, ct


def live_run(tmp_path, probe, params, duration_s, fault, tag, bag=None):
    """Driver (the truth: MOVED, noise, ``fault``; its bag to ``bag``), controller, detector
    and adapter on ``params`` for ``duration_s``; (detector status rows, adapter stats,
    detector summary)."""
    probe.clear()
    graph = write_scenario(tmp_path / f'graph_{tag}.yaml', params, {
        'sim.duration_s': duration_s, **NO_ACCELEROMETER})
    truth = write_scenario(tmp_path / f'truth_{tag}.yaml', params, {
        **MOVED, **NOISE, 'plant.fe_n': 0.0, 'sim.duration_s': 3600.0, **fault})
    with Nodes(probe.env) as nodes:
        drv = nodes.add('driver', subprocess.Popen(
            ['chrt', '-f', '10', sys.executable, 'test/live_driver.py', str(truth)]
            + ([str(bag)] if bag else []), env=probe.env, cwd=ROOT, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, start_new_session=True))
        ctl = nodes.start('controller', *node_args(graph, *RT))
        det = nodes.start('detector', *node_args(graph, *RT))
        ada = nodes.start('adapter', *node_args(
            graph, '--params-file', str(ROOT / 'config' / 'adapter.yaml'), *RT, '-p',
            f'adapter.mapping_file:={EXAMPLE_MAP}', continuous=False))
        out, _ = ada.communicate(timeout=duration_s + 240)
        assert ada.returncode == 0, out[-3000:]
        det_out, _ = det.communicate(timeout=60)
        ctl.communicate(timeout=60)
        drv.send_signal(signal.SIGINT)  # then it writes its bag
        drv_out, _ = drv.communicate(timeout=240 + duration_s)  # a long bag takes a while
        assert 'LIVE_DRIVER' in drv_out, drv_out[-3000:]
    stats = json.loads(out.split('HYDRO_FTC_ADAPTER ', 1)[1].splitlines()[0])
    summary = json.loads(det_out.split('HYDRO_FTC_NODE_SUMMARY ', 1)[1].splitlines()[0])
    rows = np.array(probe.rows[topics.DETECTOR_STATUS])
    print(f'{tag}: adapter {json.dumps(stats)}\ndetector {json.dumps(summary)}; no decision '
          f'{100 * rows[:, FIELDS.index("no_decision")].mean():.1f} % of '
          f'{len(rows)} statuses the probe got')
    return rows, stats, summary


def first_alarm_s(rows):
    alarm = rows[:, FIELDS.index('i_m')] > 0.5
    return float(rows[np.argmax(alarm), FIELDS.index('t_s')]) if alarm.any() else None


def decided_s_before(rows, t0_s, t1_s, period_s=1e-3):
    """Seconds of detector decisions (statuses not "no decision") in ``[t0_s, t1_s)``: the
    time the detector had to find a leak - a loaded host's late commands and gaps are "no
    decision" (outside the loop's envelope), and they are the host's, not the detector's."""
    t = rows[:, FIELDS.index('t_s')]
    decided = rows[:, FIELDS.index('no_decision')] < 0.5
    return float(np.count_nonzero(decided & (t >= t0_s) & (t < t1_s))) * period_s


def test_live_identify_calibrate_then_no_false_alarm_and_the_leak_within_1s(
        identified, tmp_path, fifo_probe):
    ident, ct = identified
    bag = tmp_path / 'live_fault_free'
    live_run(tmp_path, fifo_probe, ident, LEAK_ONSET_S, {'fault.ct': 0.0}, 'record', bag)
    cal = tmp_path / 'calibrated.yaml'
    res = cli(['design-threshold', '--from-bag', str(bag), '--map', str(EXAMPLE_MAP),
               '--params', str(ident), '--out', str(cal)])
    assert res.returncode == 0, res.stderr
    print(res.stdout[-1500:])
    rows, stats, summary = live_run(tmp_path, fifo_probe, cal, LEAK_ONSET_S + 3.0, {
        'fault.ct': ct, 'fault.t_f_s': LEAK_ONSET_S, 'fault.mu': 10.0}, 'leak')
    first = first_alarm_s(rows)
    # every figure in each assertion's message: a re-run prints only the first attempt's
    # traceback (scripts/test.sh --rerun-show-tracebacks), not its captured output
    calibration = ' | '.join(res.stdout.strip().splitlines()[-12:])
    decided = None if first is None else decided_s_before(rows, LEAK_ONSET_S, first)
    seen = (f'first alarm {first} s (onset {LEAK_ONSET_S} s) after {decided} s of decisions; '
            f'calibration: {calibration}; '
            f'leak run: adapter {json.dumps(stats)}; detector {json.dumps(summary)}; '
            f'{len(rows)} statuses probed')
    print('identified + calibrated live: ' + seen)
    assert summary['processed'] > 0.95 * (LEAK_ONSET_S + 3.0) * 1e3, seen
    assert len(rows) > 0.95 * summary['processed'], 'the probe lost statuses: ' + seen
    # within 1 s of the detector's decisions after the onset: a loaded CI host gave the first
    # alarm at 31.206 s (1,936 samples of the run outside the envelope); here 30.286 s, after
    # 0.004 s of decisions (the rest of the 0.286 s "no decision": late commands, hold-offs)
    assert first is not None and first >= LEAK_ONSET_S and decided <= 1.0, seen


def test_live_table_1_numbers_alarm_without_a_fault(tmp_path, fifo_probe):
    table1 = write_scenario(tmp_path / 'table1.yaml', str(ROOT / EXCITATION), {})
    rows, _, _ = live_run(tmp_path, fifo_probe, table1, 10.0, {'fault.ct': 0.0}, 'table1')
    first = first_alarm_s(rows)
    print(f'Table 1 + case2 thresholds, live, fault-free: first alarm {first} s, alarm '
          f'{rows[:, FIELDS.index("i_m")].mean() * 100:.1f} % of the statuses')
    assert first is not None
