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
                     failsafe='zero', watchdog=CommandWatchdog):
    """(detector records, plant states, watchdog) of a realtime run in which ``who`` stalls for
    ``stall_periods`` periods after sample ``stall_at``: the plant integrates them in one tick
    (no state published), or the controller answers none of the states published meanwhile.
    Also benchmarks/bench_stalls.py."""
    plant, ctl, det = PlantStage(scenario), ControllerStage(scenario), DetectorStage(scenario)
    wd = watchdog(timeout_samples, FailSafe(failsafe))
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
