"""The fault's life cycle on a realtime graph (issue 28 section 1): `hydro-ftc fault set` (the
onset printed), the leak removed (`fault.ct = 0`), `hydro-ftc fault clear` (the repair: the FTC's
theta_hat and the detector's bound restarted, the flag read back), no alarm without a fault, and a
second leak found again within 1 s.

On main 4df4187 `fault clear` was `/plant/clear_fault` + `/detector/clear`: theta_hat still
compensated the removed leak (1.41e-7), V3 stayed 1e4-2e5 against Vr = 2,000 for ~2 s and the
flag was back on 4-11 ms after the clear (docs/notes.md §4 "Repair and acknowledgement")."""
import re
import subprocess
import sys

import numpy as np
import pytest

from graph_support import ROOT, run_graph, wait_for
from hydro_ftc.core import topics


QUIET_S = 1.5       # the window after the repair that must have no alarm (s of samples)
REDETECT_S = 1.0    # the second leak must be detected this soon after its onset (simulated s)
LEAK = 4.5e-7       # the paper's Case 1 leak, m^3/(s sqrt(Pa))
DURATION_S = 300.0  # longer than the test needs: it ends the run with SIGINT when done


# a light probe: the detector and controller statuses only (the other per-sample topics and
# the residual would cost the shared cores what the realtime graph needs)
pytestmark = pytest.mark.probe(sample_topics=(topics.DETECTOR_STATUS, topics.CONTROLLER_STATUS),
                               residuals=False)


def cli(probe, *args):
    """``hydro-ftc ARGS`` on the probe's domain: (returncode, stdout + stderr)."""
    proc = subprocess.run([sys.executable, '-m', 'hydro_ftc.app.cli', *args, '--domain-id',
                           str(probe.domain_id), '--timeout', '60'], env=probe.env, cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    return proc.returncode, proc.stdout + proc.stderr


def rows(probe, topic, fields):
    """The probe's rows of ``topic`` so far as {field: array}, ordered by sample."""
    with probe.lock:
        got = np.array(list(probe.rows[topic]), dtype=float).reshape(-1, len(fields))
    got = got[np.argsort(got[:, 0], kind='stable')]
    return {f: got[:, i] for i, f in enumerate(fields)}


def detector(probe):
    return rows(probe, topics.DETECTOR_STATUS, topics.DETECTOR_STATUS_FIELDS)


def latest(probe, topic=topics.DETECTOR_STATUS):
    return probe.latest_sample(topic)


def fault_set(probe):
    """`hydro-ftc fault set LEAK`; the onset it printed (s)."""
    code, out = cli(probe, 'fault', 'set', f'{LEAK:g}')
    assert code == 0, out
    found = re.search(r'onset: T_f = ([0-9.]+) s', out)
    assert found, f'fault set printed no onset:\n{out}'
    return float(found.group(1))


def after_onset(probe, t0_s):
    """What the probe's detector statuses say after ``t0_s`` (for a failure message)."""
    d = detector(probe)
    sel = d['t_s'] >= t0_s
    if not sel.any():
        return f'no detector status after {t0_s} s (last sample {latest(probe)})'
    ratio = d['v3'][sel] / d['vr'][sel]
    return (f'{sel.sum()} statuses after {t0_s} s up to sample {int(d["sample"][sel][-1])}: '
            f'no decision {int(d["no_decision"][sel].sum())}, V3 > Vr '
            f'{int(d["raw_violation"][sel].sum())}, max V3/Vr {np.max(ratio):.3g}, I_m = 1 '
            f'{int((d["i_m"][sel] > 0.5).sum())}')


def detected_after(probe, t0_s):
    """The first detector status at or after ``t0_s`` with I_m = 1 (its t_s), or None."""
    d = detector(probe)
    hit = np.flatnonzero((d['t_s'] >= t0_s - 1e-9) & (d['i_m'] > 0.5))
    return float(d['t_s'][hit[0]]) if hit.size else None


def test_inject_remove_repair_no_alarm_then_a_second_leak_is_found(tmp_path, probe):
    """`hydro-ftc run --mode realtime` (SCHED_FIFO nodes, CPU placement: a hand-started graph
    without them was outside the loop's envelope - no decision - in every sample of a loaded
    2-core host), driven with the CLI as a person would."""
    run_graph(tmp_path, 'fault_free.yaml', {'sim.duration_s': DURATION_S}, 'ff', '--mode',
              'realtime', probe=probe, observers=None, during=lambda graph: _life_cycle(probe),
              interrupt='launcher', expect_code=130)   # ended by the test's SIGINT


def _life_cycle(probe):
    assert wait_for(lambda: latest(probe) > 1000), 'the realtime graph did not run'

    onset1 = fault_set(probe)
    assert wait_for(lambda: detected_after(probe, onset1) is not None, 120.0), \
        f'the first leak (onset {onset1} s) was not detected: {after_onset(probe, onset1)}'
    code, out = cli(probe, 'param', 'set', '/plant', 'fault.ct', '0.0')  # the leak removed
    assert code == 0, out
    removed_k = latest(probe)
    assert wait_for(lambda: latest(probe) > removed_k + 300, 60.0)

    code, out = cli(probe, 'fault', 'clear')                   # the repair
    assert code == 0, out
    for service in ('/plant/clear_fault', '/controller/reset_adaptation', '/detector/repair'):
        assert f'{service}:' in out, out
    assert 'I_m = 0 0.5 s after the repair: no alarm' in out, out

    def restart_row():
        d = detector(probe)
        hit = np.flatnonzero((d['sample'] > removed_k) & (d['v3'] == d['vr']) & (d['i_m'] < 0.5))
        return int(d['sample'][hit[0]]) if hit.size else None
    assert wait_for(lambda: restart_row() is not None, 60.0), 'no restarted bound recorded'
    k_rep = restart_row()
    quiet_end = k_rep + int(QUIET_S * 1000)
    assert wait_for(lambda: latest(probe) > quiet_end, 120.0)
    d = detector(probe)
    window = (d['sample'] >= k_rep) & (d['sample'] <= quiet_end)
    # the probe's rows are best effort: a quarter of the window's samples is enough to see it,
    # and the detector must have decided on some of them or "no alarm" says nothing
    assert window.sum() > 0.25 * QUIET_S * 1000, f'the probe missed the window: {window.sum()}'
    decided = int((window & (d['no_decision'] < 0.5)).sum())
    assert decided >= 100, f'{decided} decisions in the quiet window: {after_onset(probe, 0)}'
    alarms = d['sample'][window & (d['i_m'] > 0.5)]
    assert alarms.size == 0, (f'{alarms.size} alarm samples without a fault after the repair at '
                              f'sample {k_rep}, first {alarms[:5]}; max V3/Vr '
                              f'{np.max(d["v3"][window] / d["vr"][window]):.3g}')
    ctl = rows(probe, topics.CONTROLLER_STATUS, topics.CONTROLLER_STATUS_FIELDS)
    after = (ctl['sample'] > k_rep) & (ctl['sample'] <= quiet_end)
    assert after.any() and np.max(np.abs(ctl['theta_hat'][after])) < 0.05 * LEAK, \
        'theta_hat was not restarted by the repair'

    onset2 = fault_set(probe)
    assert onset2 * 1000 > quiet_end
    assert wait_for(lambda: detected_after(probe, onset2) is not None
                    or latest(probe) > (onset2 + 3 * REDETECT_S) * 1000, 120.0)
    t_det = detected_after(probe, onset2)
    assert t_det is not None and t_det - onset2 <= REDETECT_S, \
        f'second leak (onset {onset2} s): detected at {t_det}; {after_onset(probe, onset2)}'
