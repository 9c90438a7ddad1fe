"""A stall of the plant process itself, in the realtime loop emulated without ROS: the stages of
the graph (``engine.PlantStage``, ``ControllerStage``, ``DetectorStage``) and the plant's
``engine.CommandWatchdog``, one tick per period, the controller answering every published
state at once - and one tick that integrates 351 periods (the plant stopped 0.35 s).

On main 7906308 the watchdog counted published samples, so that tick held the last command for
all 351 periods: the actuator ran open loop. With the stall at sample 3574 of the fault-free
scenario (the rod moving at -1.1 m/s - the recording of test/test_graph_replay.py where this
was found) the rod ran from -0.090 m to -0.437 m, the command sat at its 10 V limit and I_m
rose at 4.029 s (the graph's recording: 4.043 s); 21 of 65 such stalls (50-500 periods, every
0.5 s from 1 s to 7 s) ended in a false alarm. The watchdog now runs on the plant's own clock:
the held command for 20 periods, the fail-safe for the rest, and no alarm in the 65.
"""
import numpy as np
import pytest

from hydro_ftc.core.engine import (CommandWatchdog, ControllerStage, DetectorStage, FailSafe,
                                   PlantStage)
from hydro_ftc.core.params import load_scenario, with_overrides


def emulate_realtime(scenario, stall_at, stall_periods, timeout_samples=20, who='plant',
                     failsafe='zero', watchdog=CommandWatchdog, hold_damping_vspm=None):
    """(detector records, plant states, watchdog) of a realtime run in which ``who`` stalls for
    ``stall_periods`` periods after sample ``stall_at``: the plant integrates them in one tick
    (no state published), or the controller answers none of the states published meanwhile.
    ``hold_damping_vspm``: the hold's damping (None: FailSafe's default). Also
    benchmarks/bench_stalls.py."""
    plant, ctl, det = PlantStage(scenario), ControllerStage(scenario), DetectorStage(scenario)
    fs = FailSafe(failsafe) if hold_damping_vspm is None else \
        FailSafe(failsafe, damping_vspm=hold_damping_vspm)
    wd = watchdog(timeout_samples, fs)
    n = round(scenario.sim.duration_s / scenario.sim.control_period_s)
    u_v, cmd_k, flag, k = 0.0, -1, False, 0
    states, records = [], []
    while k < n:
        late = stall_periods if (who == 'plant' and k == stall_at) else 0
        due = min(n, k + 1 + late)
        wd.advance(plant, due, u_v, cmd_k)
        k = due
        state, _ = plant.sample(k)
        rec = det.update(state)
        if who != 'controller' or not stall_at <= k < stall_at + stall_periods:
            cmd, _ = ctl.compute(state, flag)
            wd.answered()
            u_v, cmd_k = cmd.u_v, k
        flag = rec.i_m > 0.5
        states.append(state)
        records.append(rec)
    return records, states, wd


@pytest.fixture(scope='module')
def fault_free(scenarios_dir):
    return with_overrides(load_scenario(scenarios_dir / 'fault_free.yaml'),
                          {'sim.duration_s': 5.0})


@pytest.mark.parametrize('stall_at', [3574, 3000])
def test_a_plant_stall_in_fast_motion_trips_the_watchdog_and_raises_no_alarm(fault_free,
                                                                            stall_at):
    records, states, wd = emulate_realtime(fault_free, stall_at, 350)
    k = np.array([s.sample for s in states])
    after = int(np.flatnonzero(k > stall_at)[0])
    y_before, y_after = states[after - 1].y_m, states[after].y_m
    # 20 periods of the held command, then the fail-safe: the rod stops within a few cm
    assert wd.trips == wd.stall_trips == 1 and wd.samples == 331
    assert states[after].held_command_sample == -1
    assert abs(y_after - y_before) < 0.05, (y_before, y_after)   # 7906308: 0.347 m, 0.409 m
    assert records[after].no_decision
    i_m = np.array([r.i_m for r in records])
    assert not i_m.any(), f'false alarm at {states[int(np.argmax(i_m))].t_s:.3f} s'


def test_the_emulation_sees_a_real_fault_after_the_stall(scenarios_dir):
    """The same stall 1 s before Case 1's abrupt leak: the leak is still detected, as soon as
    without the stall - the stall restarts the bound (42), it does not mask what follows."""
    case1 = load_scenario(scenarios_dir / 'case1.yaml')
    t_f = case1.fault.t_f_s
    case1 = with_overrides(case1, {'sim.duration_s': t_f + 1.5})
    stall_at = round((t_f - 1.0) / case1.sim.control_period_s)
    rises = []
    for stall in (350, 0):
        records, states, wd = emulate_realtime(case1, stall_at, stall)
        rises.append(next((s.t_s for s, r in zip(states, records) if r.i_m > 0.5), None))
        assert wd.stall_trips == (1 if stall else 0)
    assert rises[0] is not None and t_f <= rises[0] < t_f + 1.0, (t_f, rises)
    assert rises[0] == pytest.approx(rises[1], abs=0.005), rises


@pytest.mark.parametrize('who,periods,stall_at', [('plant', 350, 3250), ('plant', 200, 5250),
                                                  ('controller', 350, 4250),
                                                  ('controller', 200, 6250)])
def test_the_damped_hold_rings_no_false_alarm_after_a_long_stall(scenarios_dir, who, periods,
                                                                  stall_at):
    """``failsafe: hold`` after a 0.2-0.35 s stall in a fault-free run: the proportional hold
    (k_d = 0, main 8408267) rang, the law saturated after the release and I_m rose (34 of 48
    such stalls from 1.25 s, benchmarks/bench_stalls.py --failsafe hold --hold-damping 0); the
    damped hold (20 V s/m, the default) raises none (0 of 48)."""
    scenario = with_overrides(load_scenario(scenarios_dir / 'fault_free.yaml'),
                              {'sim.duration_s': 8.0})
    damped, _, wd = emulate_realtime(scenario, stall_at, periods, who=who, failsafe='hold')
    assert wd.trips == 1 and wd.failsafe.damping_vspm == 20.0
    assert not any(r.i_m > 0.5 for r in damped)
    ringing, _, _ = emulate_realtime(scenario, stall_at, periods, who=who, failsafe='hold',
                                     hold_damping_vspm=0.0)
    assert any(r.i_m > 0.5 for r in ringing), 'the undamped hold no longer rings: test moot'


def test_the_damped_hold_still_holds_a_leaking_actuator(scenarios_dir):
    """Case 1's leak, the controller stopped for 1 s at 7 s (982 fail-safe samples): the damped
    hold keeps the rod within 1 cm of where the watchdog tripped at the end (-0.62 cm; the
    proportional 500 V/m hold -0.38 cm, a gentler 100 V/m one -2.27 cm)."""
    scenario = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                              {'sim.duration_s': 9.0})
    _, states, wd = emulate_realtime(scenario, 7000, 1000, who='controller', failsafe='hold')
    held = np.array([s.held_command_sample for s in states])
    y = np.array([s.y_m for s in states])
    fs = np.flatnonzero(held == -1)
    assert len(fs) > 900
    assert abs(y[fs[-1]] - wd.failsafe.y_trip_m) < 0.01
