"""The fault's life cycle in the core (issue 28 section 1): a repair (ClosedLoop.repair, the
graph's `hydro-ftc fault clear`) removes the leak and restarts theta_hat (47) and the bound (42)
with I_m := 0, so no fault gives no alarm and a second leak is found again; an acknowledgement
(ClosedLoop.clear_alarm, `/detector/clear`) clears I_m only. `hydro-ftc replay` reproduces a run
with repairs sample for sample. On main 4df4187 there was no repair: the clear of the leak and
the alarm was followed by a new alarm 7 ms later and 1.99 s of false alarm."""
import numpy as np
import pytest

from hydro_ftc.analysis import replay
from hydro_ftc.app import live
from hydro_ftc.core.engine import THETA_HAT0
from hydro_ftc.core.params import load_scenario

from analysis_helpers import live_trace
from graph_support import SCENARIOS

T = 1e-3
LEAK = 4.5e-7


def _run(steps, duration=9.0, overrides=None):
    scen = load_scenario(SCENARIOS / 'fault_free.yaml',
                         {'sim.duration_s': duration, **(overrides or {})})
    return scen, live_trace(scen, steps)


def _removed_and_acknowledged(loop):
    loop.set_fault(ct=0.0)
    loop.clear_alarm()


@pytest.fixture(scope='module')
def repaired():
    """Leak at 2 s, repaired at 5 s, a second leak at 7 s."""
    return _run({2000: lambda lp: lp.set_fault(ct=LEAK), 5000: lambda lp: lp.repair(),
                 7000: lambda lp: lp.set_fault(ct=LEAK)})


def _rises(tr):
    i = tr['i_m'] > 0.5
    return tr['t_s'][1:][i[1:] & ~i[:-1]]


def test_repair_gives_no_alarm_without_a_fault_and_finds_a_second_leak(repaired):
    _, tr = repaired
    t, i_m = tr['t_s'], tr['i_m'] > 0.5
    rises = _rises(tr)
    assert rises.size == 2, rises
    assert 2.0 < rises[0] < 3.0
    assert not i_m[(t >= 5.0) & (t < 7.0)].any(), 'alarm without a fault after the repair'
    assert 7.0 < rises[1] <= 8.0, 'the second leak was not found within 1 s'
    # theta_hat restarted: the sample after the repair uses THETA_HAT0 (one Euler step of (47)
    # with the I_m(k-1) already computed at most)
    k = 5000
    assert tr['theta_hat'][k - 1] > 1e-7
    assert abs(tr['theta_hat'][k] - THETA_HAT0) < 0.01 * LEAK
    # the bound restarted at the repair's sample: Vr(t_k) = V3(t_k), no decision for the
    # gap's hold-off, and never violated until the second leak
    assert tr['vr'][k] == tr['v3'][k] and tr['no_decision'][k] == 1.0
    assert tr['no_decision'][k:k + 100].all() and not tr['no_decision'][k + 100:7000].any()
    assert not tr['raw_violation'][k:7000].any()
    assert tr['ct_true'][k] == 0.0 and tr['ct_true'][7000] == LEAK


def test_acknowledge_only_keeps_the_adaptation_and_the_bound():
    """clear_alarm alone: theta_hat still compensates the removed leak, V3 > Vr goes on and the
    alarm is back at once (what `hydro-ftc fault ack` says it does)."""
    _, tr = _run({2000: lambda lp: lp.set_fault(ct=LEAK), 5000: _removed_and_acknowledged},
                 duration=6.0)
    rises = _rises(tr)
    assert rises.size == 2 and 5.0 < rises[1] < 5.1, rises
    assert tr['theta_hat'][5000] > 1e-7


def test_replay_reproduces_a_run_with_a_repair(repaired):
    scen, tr = repaired
    outputs, _ = replay.run_detector(tr, scen)
    for field in ('i_m', 'no_decision', 'raw_violation', 'fault_class'):
        np.testing.assert_array_equal(outputs[field], tr[field], err_msg=field)
    for field in ('v3', 'vr', 'residual'):
        np.testing.assert_allclose(outputs[field], tr[field], rtol=1e-12, atol=0.0,
                                   err_msg=field)
    rows = replay.repair_rows(tr)
    assert list(np.flatnonzero(rows)) == [0, 5000]   # sample 0 (t = t0) and the repair


def test_replay_does_not_take_a_gap_restart_for_a_repair():
    """A restart by "no decision" (a gap) also has Vr = V3; the replay's own rule restarts the
    bound there and a what-if replay keeps its own I_m (not cleared as a repair would)."""
    scen, tr = _run({1000: lambda lp: lp.set_fault(ct=LEAK)}, duration=3.0)
    keep = np.ones(len(tr['t_s']), bool)
    keep[2000:2010] = False                  # a gap in the rows the replay is fed
    sub = {f: v[keep] for f, v in tr.items()}
    outputs, _ = replay.run_detector(sub, scen)
    i = int(np.flatnonzero(sub['sample'] == 2010)[0])
    assert outputs['vr'][i] == outputs['v3'][i] and outputs['no_decision'][i] == 1.0
    assert outputs['i_m'][i] == 1.0           # held through the gap, not cleared


def test_flag_readback_says_what_the_flag_is():
    assert 'I_m = 0 0.5 s after the repair: no alarm' in live.flag_readback([True, False],
                                                                          'repair', 0.5)
    back = live.flag_readback([False, True], 'repair', 0.5)
    assert 'I_m = 1' in back and 'still there' in back
    back = live.flag_readback([True], 'acknowledgement', 0.5)
    assert 'I_m = 1' in back and 'hydro-ftc fault clear' in back
    assert 'nothing received' in live.flag_readback([], 'repair', 0.5)
    assert live.REPAIR_SERVICES == ('/plant/clear_fault', '/controller/reset_adaptation',
                                    '/detector/repair')


def test_fault_usage_names_clear_and_ack(capsys):
    assert live.fault_main(['bogus']) == 2
    err = capsys.readouterr().err
    assert 'fault ack' in err and 'repaired' in err


def test_analyze_states_episodes_repairs_and_acknowledgements(tmp_path):
    """The report says the life cycle: leak 1 at 1 s, acknowledged at 1.5 s (the alarm comes
    back), removed and repaired at 2.5 s, leak 2 at 3.5 s (issue 28: on main 4df4187 the
    report had neither a repair nor an acknowledgement)."""
    import json

    from analysis_helpers import cli, write_run
    scen, tr = _run({1000: lambda lp: lp.set_fault(ct=LEAK), 1500: lambda lp: lp.clear_alarm(),
                     2500: lambda lp: lp.repair(), 3500: lambda lp: lp.set_fault(ct=LEAK)},
                    duration=4.5)
    write_run(tmp_path / 'run', scen, tr)
    res = cli(['analyze', str(tmp_path / 'run'), '--out', str(tmp_path / 'report')])
    assert res.returncode == 0, res.stderr
    life = json.loads((tmp_path / 'report' / 'metrics.json').read_text())['life_cycle']
    assert (life['n_repairs'], life['n_acknowledgements']) == (1, 1)
    got = [(e['event'], e['episode'], round(e['t_s'], 3)) for e in life['events']]
    assert got[:2] == [('onset', 1, 1.0), ('detected', 1, got[1][2])]
    assert ('acknowledgement', None, 1.5) in got
    assert got.index(('leak removed', 1, 2.5)) < got.index(('repair', None, 2.5))
    assert ('onset', 2, 3.5) in got
    # each episode's isolation (issue 29 item 2): the leak isolated, and said right
    assert [g[:2] for g in got if g[1] == 2] == [('onset', 2), ('detected', 2), ('isolated', 2)]
    assert {e['detail'] for e in life['events'] if e['event'] == 'isolated'} == {
        'as internal_leak: right'}
    line = [ln.strip() for ln in res.stderr.splitlines() if 'Fault life cycle:' in ln]
    assert len(line) == 1 and 'acknowledgement 1.500 s' in line[0] \
        and 'leak 1 removed 2.500 s; repair 2.500 s' in line[0], res.stderr
    html = (tmp_path / 'report' / 'report.html').read_text()
    assert 'Fault life cycle: episodes, repairs, acknowledgements' in html
