"""The closed-loop engine (hydro_ftc/core/engine.py): input validation, the lockstep input rule,
the live-fault onset rule, the fail-safe law, the non-finite guard and data gaps."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hydro_ftc.core import topics
from hydro_ftc.core.engine import (COMMAND_AGE_LIMIT_SAMPLES, ClosedLoop, CommandWatchdog,
                                   ControllerStage, DetectorStage, FailSafe, InvalidRecord,
                                   LockstepInputs, PlantStage, check_window, trace_row,
                                   validate)
from hydro_ftc.core.params import load_scenario
from hydro_ftc.core.simulator import simulate

T = 1e-3


@pytest.fixture(scope='module')
def case1(scenarios_dir):
    return load_scenario(scenarios_dir / 'case1.yaml', {'sim.duration_s': 1.0,
                                                        'fault.t_f_s': 0.5})


def state(k, **kw):
    values = dict(zip(topics.STATE_FIELDS, (k, k * T, 0.0, 0.0, 0.0, 3.5e6, 3.5e6, 0.0, k - 1)))
    values.update(kw)
    return tuple(values[f] for f in topics.STATE_FIELDS)


def test_validate_accepts_a_good_record_as_its_named_tuple():
    rec = validate(topics.STATE_RECORD, state(7), T)
    assert rec.sample == 7 and rec.p1_pa == 3.5e6 and rec._fields == topics.STATE_FIELDS


@pytest.mark.parametrize('values, kind', [
    (state(3)[:-1], 'length'),
    ((), 'length'),
    (state(3, y_m=math.nan), 'non_finite'),
    (state(3, p2_pa=math.inf), 'non_finite'),
    (state(3, sample=math.nan), 'non_finite'),
    (state(3, sample=-1.0, t_s=-1e-3), 'index'),
    (state(3, sample=2.5, t_s=2.5e-3), 'index'),
    (state(3, sample=1e300, t_s=1e297), 'index'),
    (state(3, t_s=0.5), 'time'),
])
def test_validate_rejects_with_a_kind(values, kind):
    with pytest.raises(InvalidRecord) as err:
        validate(topics.STATE_RECORD, values, T)
    assert err.value.kind == kind


N_STATE = len(topics.STATE_FIELDS)
FINITE = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12)


@st.composite
def state_records(draw):
    """A well-formed 9-value state record (integer sample, t_s = sample * T, finite values),
    then NaN / +-inf put into a drawn set of its fields (none in about a third of the
    records): every record reaches the non-finite check and only it decides."""
    k = draw(st.integers(0, 2 ** 40))
    values = [float(k), k * T] + draw(st.lists(FINITE, min_size=N_STATE - 2,
                                               max_size=N_STATE - 2))
    bad = draw(st.sets(st.integers(0, N_STATE - 1), max_size=3) | st.just(set()))
    for i in bad:
        values[i] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    return values, bad


@settings(max_examples=300, deadline=None)
@given(state_records())
def test_validate_passes_exactly_the_finite_records_and_never_a_non_finite_one(case):
    values, bad = case
    if bad:
        with pytest.raises(InvalidRecord) as err:
            validate(topics.STATE_RECORD, values, T)
        assert err.value.kind == 'non_finite'
        assert f': {topics.STATE_FIELDS[min(bad)]} = ' in str(err.value)   # the first bad one
    else:
        rec = validate(topics.STATE_RECORD, values, T)
        assert tuple(rec) == tuple(values) and rec._fields == topics.STATE_FIELDS


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize('field', topics.STATE_FIELDS)
def test_validate_refuses_a_non_finite_value_in_every_field(field, bad):
    """Each field on its own (the drawn sets above favour the first fields)."""
    with pytest.raises(InvalidRecord) as err:
        validate(topics.STATE_RECORD, state(123, **{field: bad}), T)
    assert err.value.kind == 'non_finite' and f': {field} = ' in str(err.value)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=12))
def test_validate_of_arbitrary_floats_raises_only_invalid_record(values):
    """Random lists are nearly never valid (length, index): only InvalidRecord comes out,
    and whatever passes is finite."""
    try:
        rec = validate(topics.STATE_RECORD, values, T)
    except InvalidRecord:
        return
    assert all(math.isfinite(x) for x in rec)
    assert rec.sample == int(rec.sample) and abs(rec.t_s - rec.sample * T) <= 1e-6


def test_check_window():
    check_window(topics.STATE_RECORD, 5, 5, 10)
    with pytest.raises(InvalidRecord, match='window'):
        check_window(topics.STATE_RECORD, 11, 5, 10)


def rec(k):
    return validate(topics.STATE_RECORD, state(k), T)


def test_lockstep_inputs_pair_state_k_with_flag_k_minus_1_in_order():
    inp = LockstepInputs(window=10)
    inp.add_state(rec(1))
    assert list(inp.ready()) == []          # sample 0 missing
    inp.add_state(rec(0))
    out = list(inp.ready())
    assert [(s.sample, f) for s, f in out] == [(0, False)]  # k = 0 needs no flag
    inp.add_flag(0, True)
    assert [(s.sample, f) for s, f in inp.ready()] == [(1, True)]
    with pytest.raises(InvalidRecord) as err:
        inp.add_state(rec(1))                # already computed
    assert err.value.kind == 'duplicate'
    with pytest.raises(InvalidRecord) as err:
        inp.add_state(rec(2 + 10 ** 9))      # far ahead: must not be buffered
    assert err.value.kind == 'window' and not inp.states


def test_live_fault_onset_rule(case1):
    free = load_scenario(None, {'fault.ct': 0.0, 'fault.t_f_s': 6.0})
    stage = PlantStage(free)
    for k in range(100):
        stage.sample(k)
        stage.apply(0.0)
    stage.sample(100)
    f = stage.set_fault(ct=4.5e-7)           # no fault active: starts now, at t_100
    assert f.ct == 4.5e-7 and f.t_f_s == pytest.approx(0.1)
    stage.apply(0.0)
    stage.sample(101)
    f = stage.set_fault(ct=1e-7)             # active: the onset stays
    assert f.t_f_s == pytest.approx(0.1)
    f = stage.set_fault(ct=0.0)              # ends the fault
    f = stage.set_fault(ct=2e-7)             # a new fault starts now
    assert f.t_f_s == pytest.approx(0.101)
    f = stage.set_fault(t_f_s=3.0)           # an explicit onset is taken as given
    assert f.t_f_s == 3.0 and f.ct == 2e-7
    # a file fault still ahead (T_f = 6 s) is started now by a live change of C_t
    ahead = PlantStage(case1)
    assert ahead.set_fault(ct=1e-7).t_f_s == 0.0


def test_truth_records_the_fault_in_force(case1):
    trace, _ = simulate(case1)
    t = trace['t_s']
    assert (trace['ct_true'] == 4.5e-7).all() and (trace['t_f_s'] == 0.5).all()
    assert (trace['eta'][t <= 0.5] == 0.0).all() and (trace['eta'][t > 0.5] > 0).all()
    assert (trace['fault_leak_lpm'][t <= 0.5] == 0.0).all()
    assert np.abs(trace['fault_leak_lpm'][t > 0.6]).max() > 1.0
    # u_applied_v of sample k is the command of sample k-1
    np.testing.assert_array_equal(trace['u_applied_v'][1:], trace['u_v'][:-1])
    assert (trace['failsafe'] == 0.0).all()


def test_failsafe_laws():
    zero = FailSafe('zero')
    zero.trip(0.1)
    assert zero.command_v(0.2) == 0.0
    hold = FailSafe('hold', gain_vpm=100.0)
    hold.trip(0.1)
    assert hold.command_v(0.1) == 0.0 and hold.command_v(0.11) == pytest.approx(-1.0)
    with pytest.raises(ValueError):
        FailSafe('brake')


def test_failsafe_hold_keeps_position_zero_lets_the_leak_move_it(case1):
    """Plant alone with a live leak: hold keeps the piston near the trip position."""
    leak = load_scenario(None, {'fault.ct': 4.5e-7, 'fault.t_f_s': 0.0, 'fault.mu': 1000.0,
                                'plant.fe_n': 500.0})
    drift = {}
    for mode in ('zero', 'hold'):
        stage, fs = PlantStage(leak), FailSafe(mode, 500.0)
        fs.trip(stage.x[0])
        for k in range(500):
            s, _ = stage.sample(k)
            stage.apply(fs.command_v(s.y_m), failsafe=True)
        drift[mode] = abs(stage.x[0] - fs.y_trip_m)
        assert stage.sample(500)[1].failsafe == 1.0
    assert drift['hold'] < drift['zero']


def test_controller_never_outputs_non_finite(case1, monkeypatch):
    stage = ControllerStage(case1)
    good = rec(0)
    cmd, _ = stage.compute(good, False)
    assert math.isfinite(cmd.u_v)
    theta = stage.theta_hat
    monkeypatch.setattr(stage, 'trajectory', lambda t: (math.nan,) * 4)
    cmd, status = stage.compute(rec(1), True)
    assert cmd.u_v == 0.0 and stage.non_finite == 1 and stage.theta_hat == theta


def test_detector_gap_is_no_decision(case1):
    stage = DetectorStage(case1)
    stage.gap_holdoff_s = 0.05
    stage.persistence_s = 0.0
    assert stage.update(rec(0)).i_m == 0.0                        # V3(0) sets Vr(0)
    huge = validate(topics.STATE_RECORD, state(1, y_m=0.05), T)   # V3 >> Vr
    assert stage.update(huge).i_m == 1.0                          # instantaneous (45)
    stage.clear()
    out = stage.update(validate(topics.STATE_RECORD, state(300, y_m=0.05), T))  # 298 missing
    assert out.no_decision == 1.0 and out.i_m == 0.0 and out.vr == out.v3  # (42) restarted
    assert stage.missing == 298
    for k in range(301, 350):                                     # in the hold-off
        out = stage.update(validate(topics.STATE_RECORD, state(k, y_m=0.05), T))
        assert out.no_decision == 1.0 and out.i_m == 0.0
    out = stage.update(validate(topics.STATE_RECORD, state(350, y_m=0.05), T))  # decided again
    assert out.no_decision == 0.0 and out.i_m == 1.0


def test_closed_loop_rows_follow_the_trace_schema(case1):
    loop = ClosedLoop(case1)
    records = loop.step()
    assert [type(r)._fields for r in records] == [r.fields for r in topics.RECORDS]
    row = trace_row(records)
    assert len(row) == len(topics.TRACE_FIELDS)
    named = dict(zip(topics.TRACE_FIELDS, row))
    assert named['u_v'] == records[1].u_v and named['v3'] == records[3].v3
    assert named['y_ref_m'] == records[2].y_ref_m


def test_detector_fail_safe_episode_is_no_decision(case1):
    """While the plant holds its fail-safe the loop is open: no decision, bound restarted; the
    evidence is in the state record (held_command_sample = -1), so a replay sees it too."""
    stage = DetectorStage(case1)
    stage.persistence_s = 0.0
    stage.gap_holdoff_s = 0.01
    assert stage.update(rec(0)).i_m == 0.0
    for k in range(1, 6):                                    # fail-safe held: no decision
        out = stage.update(validate(topics.STATE_RECORD,
                                    state(k, y_m=0.05, held_command_sample=-1), T))
        assert out.no_decision == 1.0 and out.i_m == 0.0 and out.vr == out.v3
    assert stage.missing == 0 and stage.outside == 5
    # released: commands of k-1 again; the hold-off runs 10 samples from the last sample
    # outside the envelope (5), then the test decides again
    outs = [stage.update(validate(topics.STATE_RECORD, state(k, y_m=0.05), T))
            for k in range(6, 30)]
    assert [o.no_decision for o in outs[:9]] == [1.0] * 9 and outs[9].no_decision == 0.0
    assert not any(o.i_m for o in outs[:9])


def rec_at(k, **kw):
    return validate(topics.STATE_RECORD, state(k, **kw), T)


def test_a_late_command_beyond_the_limit_is_outside_the_envelope(case1):
    """One period late (the command of k-2 held over [t_k-1, t_k)) is ordinary jitter and is
    decided; older is overload: no decision, bound restarted."""
    stage = DetectorStage(case1)
    for k in range(3):
        stage.update(rec(k))
    late = COMMAND_AGE_LIMIT_SAMPLES
    out = stage.update(rec_at(3, held_command_sample=3 - 1 - late))
    assert out.no_decision == 0.0 and stage.outside == 0
    out = stage.update(rec_at(4, y_m=0.05, held_command_sample=4 - 2 - late))
    assert out.no_decision == 1.0 and out.vr == out.v3 and stage.outside == 1


def test_overload_keeps_no_decision_until_back_inside_the_envelope(case1):
    """A host that keeps answering late holds the detector in "no decision" however long it
    lasts - the hold-off counts from the last sample outside the envelope, not from the first
    (a fixed hold-off would have decided, and alarmed, after 10 samples here)."""
    stage = DetectorStage(case1)
    stage.persistence_s = 0.0
    stage.gap_holdoff_s = 0.01                      # 10 samples
    stage.update(rec(0))
    k, y = 1, 0.0
    for k in range(1, 200):                                  # every 5th command very late,
        y += 1e-4                                            # the error growing throughout
        held = k - 5 if k % 5 == 0 else k - 1
        out = stage.update(rec_at(k, y_m=y, held_command_sample=held))
        assert out.no_decision == 1.0 or k < 5, k
        assert out.i_m == 0.0, k
    decided = []
    for k in range(200, 260):                                # back inside: decided again,
        y += 1e-4                                            # and the growing error alarms
        decided.append(stage.update(rec_at(k, y_m=y)))
    assert decided[4].no_decision == 1.0 and decided[5].no_decision == 0.0  # last out: 195
    assert any(o.i_m == 1.0 for o in decided)


def test_command_watchdog_trips_on_unanswered_periods_and_releases_on_a_command(case1):
    wd = CommandWatchdog(3, FailSafe('hold', gain_vpm=100.0))
    stage = PlantStage(case1)
    assert not wd.advance(stage, 2, 1.5, 1) and not wd.active   # 2 < 3 unanswered
    assert stage.k == 2 and stage.held_command_sample == 1 and wd.samples == 0
    assert not wd.advance(stage, 3, 1.5, 1)                     # the 3rd: still held
    y_trip = stage.x[0]
    assert wd.advance(stage, 4, 1.5, 1) and wd.active and wd.trips == 1   # trips once ...
    assert not wd.advance(stage, 6, 1.5, 1) and wd.trips == 1   # ... not again while active
    assert wd.samples == 3 and stage.failsafe and stage.held_command_sample == -1
    assert wd.failsafe.y_trip_m == y_trip                     # hold where it tripped
    assert wd.failsafe.command_v(y_trip + 0.01) == pytest.approx(-1.0)
    state6, truth6 = stage.sample(6)
    assert state6.held_command_sample == -1 and truth6.failsafe == 1.0
    assert wd.stall_trips == 0                                 # ticks of one period
    assert wd.answered() and not wd.active and wd.unanswered == 0
    assert not wd.answered()                                  # released only once
    with pytest.raises(ValueError):
        CommandWatchdog(0, FailSafe())


def test_a_stall_of_the_plant_itself_trips_the_watchdog_inside_the_tick(case1):
    """One tick integrating 44 periods (the plant process stalled): the command of the last
    sample is held for the timeout's periods, the fail-safe for the rest - the valve driver's
    watchdog runs on its own clock. On main 7906308 it counted published samples, so the held
    command ran the actuator open loop for the whole stall (issue 14)."""
    wd = CommandWatchdog(3, FailSafe('zero'))
    stage = PlantStage(case1)
    for k in range(1, 7):                     # the design loop: one period, one command
        assert not wd.advance(stage, k, 0.5, k - 1) and wd.answered() is False
    held = []
    apply = stage.apply

    def recorded_apply(u_v, failsafe=False, command_sample=-1):
        held.append((u_v, failsafe))
        apply(u_v, failsafe, command_sample)
    stage.apply = recorded_apply
    assert wd.advance(stage, 50, 0.5, 6)
    assert held[:3] == [(0.5, False)] * 3 and held[3:] == [(0.0, True)] * 41
    assert wd.trips == wd.stall_trips == 1 and wd.samples == 41
    assert stage.sample(50)[0].held_command_sample == -1


def test_one_object_per_stage_and_one_design_model_per_run(scenarios_dir, monkeypatch):
    """Each stage is one holder of a Config and a Memory (NamedTuples) around the pure step
    (issue 30 item 1): the wrapper classes only tests used are gone, and the stages of one run
    (the three nodes composed, simulate()'s loop, the isolation's constants) share one design
    model, built once."""
    from hydro_ftc.core import controller, detector, engine, plant
    from hydro_ftc.core.controller import DesignModel
    for module, name in ((controller, 'Controller'), (detector, 'Detector'), (plant, 'Plant')):
        assert not hasattr(module, name), f'{module.__name__}.{name} is back'
    built = []
    real = DesignModel.from_params.__func__
    monkeypatch.setattr(DesignModel, 'from_params',
                        classmethod(lambda cls, *a, **kw: built.append(1) or real(cls, *a, **kw)))
    scen = load_scenario(scenarios_dir / 'case2.yaml', {'sim.duration_s': 0.01,
                                                        'plant.fe_n': 123.0})  # not cached yet
    ps, cs, ds, loop = PlantStage(scen), ControllerStage(scen), DetectorStage(scen), \
        ClosedLoop(scen)
    assert len(built) == 1
    assert cs.config.design is ds.config.design is loop.config.design
    for holder, cfg in ((ps, engine.PlantConfig), (cs, engine.ControllerConfig),
                        (ds, engine.DetectorStageConfig)):
        assert isinstance(holder.config, cfg) and isinstance(holder.memory, tuple)
    assert ds.config.isolation.m == cs.config.design.m
