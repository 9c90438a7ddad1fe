"""The compiled batch core (hydro_ftc/core/batch.py) runs the same equations as the scalar core:
every trace field and every metric equal to simulate() with the Python steps to 1e-9, across
faults, sensors, mismatch, friction and trajectories; seeded noise is reproducible. The
compiled stage steps of the nodes (engine.step_functions) equal the Python ones to 1e-9 and
the compiled simulate() exactly."""
import math

import numpy as np
import pytest

from hydro_ftc.core.batch import simulate_batch, simulate_compiled
from hydro_ftc.core.params import load_scenario
from hydro_ftc.core import engine
from hydro_ftc.core.simulator import simulate as simulate_either
from hydro_ftc.core.trajectory import paper_trajectory


def simulate(scenario):
    """simulate() with the Python steps: the scalar reference of this file."""
    return simulate_either(scenario, compiled=False)


# The compiled core takes ~10-20 s to compile once per source version (numba's on-disk cache,
# hydro_ftc.core.batch.cache_dir); after that a process starts it in ~1 s. The quick run has
# one small case (test_compiled_equals_simulate_quick); the rest are marked slow.

NOISY = {'sensor.noise_y_m': 2e-6, 'sensor.noise_v_mps': 1e-3, 'sensor.noise_a_mps2': 0.05,
         'sensor.noise_p1_pa': 2e3, 'sensor.noise_p2_pa': 2e3, 'sensor.quant_y_m': 1e-6,
         'sensor.quant_p1_pa': 500.0, 'sensor.quant_p2_pa': 2000.0,
         'sensor.seed': 7}

CASES = {
    'case1': ('case1.yaml', {'sim.duration_s': 2.0, 'fault.t_f_s': 1.0}),
    'case2': ('case2.yaml', {'sim.duration_s': 2.0, 'fault.t_f_s': 0.5, 'fault.mu': 5.0}),
    'case3_nrc': ('case3.yaml', {'sim.duration_s': 2.0, 'fault.t_f_s': 1.0,
                                 'design.controller': 'nrc'}),
    'fault_free_noisy': ('fault_free.yaml', dict(NOISY, **{'sim.duration_s': 2.0})),
    'case1_noisy_estimated': ('case1.yaml', dict(NOISY, **{
        'sim.duration_s': 2.0, 'fault.t_f_s': 1.0, 'sensor.velocity': 'estimated',
        'sensor.bias_p1_pa': 1e4})),
    'mismatch_karnopp_step': ('case2.yaml', {
        'sim.duration_s': 2.0, 'fault.t_f_s': 0.5, 'mismatch.beta_e': 0.1, 'mismatch.m': -0.05,
        'mismatch.cl': 0.5, 'plant.friction_model': 'karnopp', 'plant.fe_step_n': 300.0,
        'plant.fe_step_t_s': 1.2}),
    'ramp_first_order': ('case1.yaml', {
        'sim.duration_s': 2.0, 'fault.t_f_s': 1.0, 'trajectory.kind': 'ramp_hold',
        'plant.valve_model': 'first_order'}),
    'fault_classes_noisy': ('case2.yaml', dict(NOISY, **{
        'sim.duration_s': 2.0, 'fault.t_f_s': 0.8, 'fault.ct': 0.0, 'fault.mu': 10.0,
        'fault.ext_leak_a_ct': 1e-8, 'fault.supply_drop_pa': 5e5, 'fault.p2_bias_pa': 1e5,
        'fault.friction_scale': 1.5, 'fault.valve_gain_scale': 0.8})),
    'valve_gain_isolated': ('case2.yaml', dict(NOISY, **{
        'sim.duration_s': 5.0, 'fault.t_f_s': 3.0, 'fault.ct': 0.0, 'fault.mu': 10.0,
        'fault.valve_gain_scale': 0.6})),
    'fast_small_sine': ('case1.yaml', {'sim.duration_s': 2.0, 'fault.t_f_s': 1.0,
                                       'trajectory.sine_amplitude': 0.1,
                                       'trajectory.frequency_hz': 2.0}),
}


def scenario(scenarios_dir, name):
    base, over = CASES[name]
    return load_scenario(scenarios_dir / base, over)


def assert_metrics_close(a, b, rel=1e-9, where=''):
    for key, want in b.items():
        if key in ('wall_seconds',):
            continue
        got = a[key]
        if isinstance(want, float) and isinstance(got, float):
            assert got == pytest.approx(want, rel=rel, abs=1e-300), where + key
        elif isinstance(want, list) and isinstance(got, list):   # metrics['episodes']
            assert len(got) == len(want), where + key
            for i, (g, w) in enumerate(zip(got, want)):
                assert_metrics_close(g, w, rel, f'{where}{key}[{i}].')
        else:
            assert got == want, where + key


def assert_traces_equal(got, ref):
    assert set(got) == set(ref)
    for field, want in ref.items():
        scale = max(float(np.max(np.abs(want))), 1e-300)
        err = float(np.max(np.abs(got[field] - want)))
        assert err <= 1e-9 * scale, f'{field}: max abs diff {err:g} (scale {scale:g})'


def test_compiled_equals_simulate_quick(scenarios_dir):
    """The quick run's case: the compiled loop_step equals ClosedLoop's on every trace field
    (noise, estimated velocity, a fault that is detected and adapted to) - 0.4 s of Case 1."""
    s = load_scenario(scenarios_dir / 'case1.yaml', dict(NOISY, **{
        'sim.duration_s': 0.4, 'fault.t_f_s': 0.1, 'fault.mu': 50.0, 'fault.ct': 4.5e-6,
        'sensor.velocity': 'estimated', 'detector.persistence_s': 0.0}))
    ref, ref_metrics = simulate(s)
    assert ref_metrics['first_detection_s'] is not None and ref['ftc_active'].any()
    got, metrics = simulate_compiled(s)
    assert_traces_equal(got, ref)
    assert_metrics_close(metrics, ref_metrics)


@pytest.mark.slow
@pytest.mark.parametrize('name', sorted(CASES))
def test_compiled_equals_simulate(scenarios_dir, name):
    s = scenario(scenarios_dir, name)
    ref, ref_metrics = simulate(s)
    got, metrics = simulate_compiled(s)
    assert_traces_equal(got, ref)
    assert_metrics_close(metrics, ref_metrics)


@pytest.mark.slow
def test_batch_keeps_order_and_equals_one_by_one(scenarios_dir):
    scens = [scenario(scenarios_dir, n) for n in ('case1', 'fault_free_noisy', 'case2')]
    batch = simulate_batch(scens)
    for s, m in zip(scens, batch):
        assert_metrics_close(m, simulate(s)[1])


@pytest.mark.slow
def test_noise_is_seeded(scenarios_dir):
    s = scenario(scenarios_dir, 'fault_free_noisy')
    a, _ = simulate(s)
    b, _ = simulate(s)
    np.testing.assert_array_equal(a['y_m'], b['y_m'])
    other = load_scenario(scenarios_dir / 'fault_free.yaml',
                          dict(NOISY, **{'sim.duration_s': 2.0, 'sensor.seed': 8}))
    c, _ = simulate(other)
    assert not np.array_equal(a['p1_pa'], c['p1_pa'])
    # the measurement is the truth plus noise of the stated size, on the quantisation grid
    dp = a['p1_pa'] - a['p1_true_pa']
    assert 1.5e3 < np.std(dp) < 2.5e3
    q = a['y_m'] / 1e-6
    assert np.max(np.abs(q - np.round(q))) < 1e-6
    assert math.isclose(np.std(a['y_m'] - a['y_true_m']), math.sqrt(2e-6 ** 2 + 1e-6 ** 2 / 12),
                        rel_tol=0.2)


@pytest.mark.slow
def test_sensors_off_measure_the_truth(scenarios_dir):
    trace, _ = simulate(scenario(scenarios_dir, 'case1'))
    for meas, true in (('y_m', 'y_true_m'), ('v_mps', 'v_true_mps'), ('p1_pa', 'p1_true_pa'),
                       ('p2_pa', 'p2_true_pa')):
        np.testing.assert_array_equal(trace[meas], trace[true])


@pytest.mark.slow
def test_karnopp_friction_lets_rule_45_run_literally_at_10_us(scenarios_dir):
    """The idealised reading at a 10 us control period with persistence 0 (rule (45) as
    written): with Karnopp stick-slip friction Case 2 is detected near the paper's 6.33 s and
    Case 3 is not; the tanh-regularised Stribeck map flags Case 3 on a reversal spike."""
    over = {'sim.control_period_s': 1e-5, 'sim.duration_s': 8.0, 'detector.persistence_s': 0.0,
            'plant.friction_model': 'karnopp'}
    ideal = scenarios_dir / 'ideal'
    _, m2 = simulate_compiled(load_scenario(ideal / 'case2.yaml', over))
    _, m3 = simulate_compiled(load_scenario(ideal / 'case3.yaml', over))
    assert 6.25 <= m2['first_detection_s'] <= 6.35
    assert m3['first_detection_s'] is None
    _, m3s = simulate_compiled(load_scenario(ideal / 'case3.yaml',
                                             dict(over, **{'plant.friction_model': 'stribeck'})))
    # ... after the onset at 6 s, within 1 ms of a reversal of the reference (x1d' = 0 at
    # t = 0.25 + k 0.5 s: sin(2 pi t) at its extremes)
    t3 = m3s['first_detection_s']
    assert t3 is not None and 6.0 < t3 < 8.0
    assert abs((t3 - 0.25) / 0.5 - round((t3 - 0.25) / 0.5)) * 0.5 < 1e-3, t3
    assert abs(paper_trajectory(t3)[1]) < 0.01


def test_compiled_isolation_decides_like_the_scalar_core(scenarios_dir):
    """The isolation stage and the FTC policy in the compiled loop: the valve-gain loss is
    isolated at the same sample and theta_hat is held from there on, as in simulate()."""
    s = scenario(scenarios_dir, 'valve_gain_isolated')
    ref, ref_m = simulate(s)
    trace, m = simulate_compiled(s)
    assert m['isolated_class'] == ref_m['isolated_class'] == 'valve_gain'
    assert m['isolation_time_s'] == ref_m['isolation_time_s']
    assert np.array_equal(trace['fault_class'], ref['fault_class'])
    assert np.array_equal(trace['ftc_active'], ref['ftc_active'])


def test_no_string_reaches_the_compiled_loop(scenarios_dir):
    """A string in a record costs a reference count at every call that passes the record
    (~25 ns; the plant's derivative alone is called 9 times a sample), so the compiled core
    gets each choice as its index among the parameter's choices, and the names the core's
    functions compare it with (batch.CHOICE_CONSTANTS) are bound to the same indices."""
    from hydro_ftc.core import batch
    from hydro_ftc.core.params import SPECS
    s = load_scenario(scenarios_dir / 'case1.yaml', {
        'plant.friction_model': 'karnopp', 'plant.valve_model': 'first_order',
        'sensor.velocity': 'estimated', 'trajectory.kind': 'ramp_hold'})
    cfg, _ = batch.compiled_arguments(s)

    def strings(rec, where):
        for name, value in zip(rec._fields, rec):
            if isinstance(value, tuple) and hasattr(value, '_fields'):
                yield from strings(value, f'{where}.{name}')
            elif isinstance(value, str):
                yield f'{where}.{name}'
    assert list(strings(cfg, 'cfg')) == []
    codes = batch.choice_codes()
    assert cfg.plant.friction_model == codes['FRICTION_KARNOPP'] == 1
    assert cfg.plant.valve_model == codes['VALVE_FIRST_ORDER'] == 1
    assert cfg.sensors.velocity == codes['VELOCITY_ESTIMATED'] == 1
    assert cfg.trajectory.kind == codes['KIND_RAMP_HOLD'] == 1
    for module, name, key in batch.CHOICE_CONSTANTS:
        assert getattr(module, name) in SPECS[key].choices, name


def graph_trace(scenario, compiled, repair_at=None):
    """The trace of the three stage holders stepped as the lockstep graph steps the nodes
    (plant sample -> detector -> controller on I_m(k-1) -> plant apply), with the repair's
    three calls before sample ``repair_at``."""
    from hydro_ftc.core.topics import TRACE_FIELDS
    plant = engine.PlantStage(scenario, compiled=compiled)
    ctl = engine.ControllerStage(scenario, compiled=compiled)
    det = engine.DetectorStage(scenario, compiled=compiled)
    flag, rows = False, []
    for k in range(scenario.n_samples):
        if k == repair_at:
            plant.set_fault(ct=0.0)
            ctl.reset_adaptation()
            det.repair()
        state, truth = plant.sample(k)
        status = det.update(state)
        command, ctl_status = ctl.compute(state, flag)
        flag = engine.adaptation_flag(status.i_m > 0.5, int(status.fault_class),
                                      ctl.dm.adapt_isolated)
        plant.apply(command.u_v, command_sample=k)
        rows.append(engine.trace_row(engine.SampleRecords(state, command, ctl_status, status,
                                                          truth)))
    rows = np.array(rows)
    return {name: rows[:, i] for i, name in enumerate(TRACE_FIELDS)}


def loop_trace(scenario, compiled, repair_at=None):
    from hydro_ftc.core.topics import TRACE_FIELDS
    loop = engine.ClosedLoop(scenario, compiled=compiled)
    rows = []
    for k in range(scenario.n_samples):
        if k == repair_at:
            loop.repair()
        rows.append(engine.trace_row(loop.step()))
    rows = np.array(rows)
    return {name: rows[:, i] for i, name in enumerate(TRACE_FIELDS)}


@pytest.mark.parametrize('name, overrides, repair_at', [
    ('case1.yaml', dict(NOISY, **{'sim.duration_s': 0.4, 'fault.t_f_s': 0.1, 'fault.mu': 50.0,
                                  'fault.ct': 4.5e-6, 'sensor.velocity': 'estimated',
                                  'detector.persistence_s': 0.0}), 300),
    ('case2.yaml', {'sim.duration_s': 0.8, 'fault.t_f_s': 0.3}, None)], ids=['case1', 'case2'])
def test_compiled_stage_steps_equal_the_python_ones_and_the_compiled_loop_exactly(
        scenarios_dir, name, overrides, repair_at):
    """Issue 30 item 3: the stage holders with the compiled steps (the nodes' default where
    numba is installed) equal the holders with the Python steps to 1e-9, and equal the compiled
    simulate() loop (ClosedLoop) bit for bit - the lockstep graph's equality with simulate()
    (1e-12) holds because both take the same path. Case 1: noise, estimated velocity, a
    detected and adapted leak, a repair (plant, controller and detector by three calls);
    Case 2: where the two paths part (u_v by 3e-15 V at sample 535, the reference at 676), so
    that a holder on the other path than the loop fails here."""
    s = load_scenario(scenarios_dir / name, overrides)
    python = graph_trace(s, False, repair_at)
    compiled = graph_trace(s, True, repair_at)
    assert_traces_equal(compiled, python)
    if repair_at is not None:
        assert python['i_m'].any() and python['ftc_active'].any()
        assert python['ct_true'][-1] == 0.0
    else:
        assert any(np.any(compiled[f] != python[f]) for f in python)  # the paths do differ
    for field, ref in loop_trace(s, True, repair_at).items():
        np.testing.assert_array_equal(compiled[field], ref, err_msg=field)
    for field, ref in loop_trace(s, False, repair_at).items():
        np.testing.assert_array_equal(python[field], ref, err_msg=field)


def test_one_switch_chooses_the_steps(monkeypatch):
    """HYDRO_FTC_COMPILED: 0 Python, 1 compiled, unset compiled where numba is installed; any
    other value is refused naming the variable and the allowed values."""
    s = load_scenario(None, {'sim.duration_s': 0.01})
    for value, compiled in (('0', False), ('1', True), (None, True)):
        if value is None:
            monkeypatch.delenv(engine.COMPILED_ENV, raising=False)
        else:
            monkeypatch.setenv(engine.COMPILED_ENV, value)
        assert engine.compiled_by_default() is compiled
        for stage in (engine.PlantStage(s), engine.ControllerStage(s), engine.DetectorStage(s),
                      engine.ClosedLoop(s)):
            assert stage.steps.compiled is compiled
    monkeypatch.setenv(engine.COMPILED_ENV, 'yes')
    with pytest.raises(ValueError, match='HYDRO_FTC_COMPILED=.yes.: allowed 0 .* 1 .* unset'):
        engine.compiled_by_default()


def test_one_conversion_of_the_config_for_the_compiled_core(scenarios_dir):
    """The review finding of issue 32: the compiled stage steps of the nodes
    (engine.step_functions) convert a LoopConfig and a fault with the campaign path's own
    functions (batch.compiled_config, batch.compiled_fault), not with a copy of them."""
    from hydro_ftc.core import batch
    steps = engine.step_functions(True)
    assert steps.config is batch.compiled_config
    assert steps.fault is batch.compiled_fault
    s = scenario(scenarios_dir, 'case1_noisy_estimated')
    assert batch.compiled_arguments(s)[0] == batch.compiled_config(engine.loop_config(s))


def test_borrowed_array_has_no_reference_count_and_shares_the_data():
    """run_compiled carries the isolation state borrowed (batch.loop_intrinsics): numba's
    meminfo pointer NULL (its reference counts do nothing), the same data as the owner."""
    import numba
    from numba import types
    from numba.extending import intrinsic

    from hydro_ftc.core import batch
    parts = batch.loop_intrinsics()
    borrowed, held = parts['borrowed'], parts['held']

    @intrinsic
    def meminfo_of(typingctx, a):
        def codegen(context, builder, sig, args):
            return builder.ptrtoint(builder.extract_value(args[0], 0),
                                    context.get_value_type(types.intp))
        return types.intp(a), codegen

    @numba.njit
    def probe(n):
        a = np.zeros(n)
        b = borrowed(a)
        b[1] = 7.0
        return meminfo_of(a) != 0, meminfo_of(b), a[1], b.shape[0], held(a)

    assert probe(5) == (True, 0, 7.0, 5, 0)


# -- the borrowed isolation state must not escape run_compiled (review finding) ----------------
# batch.loop_intrinsics' borrowed(a) is `a` without numba's meminfo: nothing keeps its memory
# alive but the owner, which run_compiled holds to its end (held(owner)). Returned or stored
# anywhere, the borrowed array (or a record carrying it) would outlive the owner: a
# use-after-free. numba's types allow exactly two ways out of run_compiled - its return value
# and a store into (or a method call on) something that outlives it - so these rules over
# batch.py's source cover them.

def _names(node):
    import ast
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}


def _carries_array(fn):
    """Whether the compiled function ``fn`` (by its return annotation) can return an array or a
    record that holds one (batch.takes_array's test, on the return type)."""
    ret = str(fn.__annotations__.get('return', ''))
    return any(t in ret for t in ('ndarray', 'DetectorStageMemory', 'LoopState'))


def borrow_escapes(source):
    """What in a version of batch.py's ``source`` lets the borrowed array escape (empty: none)."""
    import ast

    from hydro_ftc.core import batch
    compiled = {f.__name__: f for f in batch.SOURCE_FUNCTIONS}
    tree = ast.parse(source)
    problems = []
    calls = [(fn.name, c) for fn in ast.walk(tree) if isinstance(fn, ast.FunctionDef)
             for c in ast.walk(fn) if isinstance(c, ast.Call)
             and isinstance(c.func, ast.Name) and c.func.id == 'borrowed']
    if [name for name, _ in calls] != ['run_compiled']:
        return [f'borrowed() must be called once, in run_compiled: {calls}']
    call = calls[0][1]
    fn = next(f for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)
              and f.name == 'run_compiled')
    if len(call.args) != 1 or not isinstance(call.args[0], ast.Name):
        return ['borrowed() takes the owner by name']
    owner = call.args[0].id
    tainted = set()

    def derived(expr):
        """Whether the value of ``expr`` may carry the borrowed array."""
        if expr is None:
            return False
        if isinstance(expr, ast.Call) and isinstance(expr.func, ast.Name):
            if expr.func.id == 'borrowed':
                return True
            f = compiled.get(expr.func.id)
            if f is not None and not _carries_array(f):
                return False          # e.g. trace_row: a tuple of floats
        return any(derived(c) for c in ast.iter_child_nodes(expr)) or (
            isinstance(expr, ast.Name) and expr.id in tainted)

    def targets(node):
        if isinstance(node, ast.Assign):
            return node.targets, node.value
        if isinstance(node, (ast.AugAssign, ast.AnnAssign, ast.NamedExpr)):
            return [node.target], node.value
        if isinstance(node, ast.For):
            return [node.target], node.iter
        return [], None

    for _ in range(10):                 # to a fixed point (the loop carries the state)
        before = set(tainted)
        for node in ast.walk(fn):
            tgts, value = targets(node)
            if derived(value):
                for t in tgts:
                    if isinstance(t, (ast.Name, ast.Tuple, ast.List, ast.Starred)):
                        tainted |= _names(t)
        if tainted == before:
            break
    for node in ast.walk(fn):
        tgts, value = targets(node)
        if derived(value) and any(not isinstance(t, (ast.Name, ast.Tuple, ast.List))
                                  for t in tgts):
            problems.append(f'line {node.lineno}: stored into {ast.unparse(tgts[0])}')
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and any(
                derived(a) for a in list(node.args) + [k.value for k in node.keywords]):
            problems.append(f'line {node.lineno}: passed to {ast.unparse(node.func)}')
        if isinstance(node, (ast.Yield, ast.YieldFrom, ast.Lambda, ast.Global, ast.Nonlocal)) \
                or (isinstance(node, ast.FunctionDef) and node is not fn):
            problems.append(f'line {node.lineno}: {type(node).__name__} in run_compiled')
    binds = [n for n in ast.walk(fn) if owner in set().union(
        *(_names(t) for t in targets(n)[0]))]
    if len(binds) != 1:
        problems.append(f'the owner {owner} is bound {len(binds)} times (once: it must stay '
                        f'the array borrowed)')
    returns = [n for n in ast.walk(fn) if isinstance(n, ast.Return)]
    if len(returns) != 1 or fn.body[-1] is not returns[0]:
        problems.append('run_compiled must end in its one return')
    else:
        ret = returns[0].value
        if derived(ret):
            problems.append(f'the return value carries the borrowed array: {ast.unparse(ret)}')
        if not any(isinstance(c, ast.Call) and isinstance(c.func, ast.Name)
                   and c.func.id == 'held' and [getattr(a, 'id', None) for a in c.args]
                   == [owner] for c in ast.walk(ret)):
            problems.append(f'the return does not hold the owner: held({owner}) missing')
    return problems


def _batch_source():
    from hydro_ftc.core import batch
    with open(batch.__file__) as fh:
        return fh.read()


def test_the_borrowed_isolation_state_does_not_escape_run_compiled():
    assert borrow_escapes(_batch_source()) == []


@pytest.mark.parametrize('old, new', [
    # returned, directly or in a tuple or through another name
    ('    return n + held(owner)', '    return st'),
    ('    return n + held(owner)', '    return n + held(owner), st.detector'),
    ('    return n + held(owner)', '    keep = st\n    return n + held(owner) + len(keep)'),
    # stored into what outlives the call, or handed to a method
    ('        row = trace_row(records)', '        cfg.keep[0] = st\n'
                                          '        row = trace_row(records)'),
    ('        row = trace_row(records)', '        out.append(st)\n'
                                          '        row = trace_row(records)'),
    # the owner released before the last use, or replaced
    ('    return n + held(owner)', '    return n'),
    ('    d = st0.detector', '    d = st0.detector\n    owner = None'),
    # borrowed anywhere else
    ('def simulate_compiled(', 'def leak(a):\n    return borrowed(a)\n\n\ndef simulate_compiled('),
])
def test_the_escape_check_fails_on_a_broken_copy(old, new):
    source = _batch_source()
    assert old in source
    assert borrow_escapes(source.replace(old, new, 1)) != []


def test_run_compiled_returns_a_count_only(scenarios_dir):
    # the compiled signatures: the one return value is an integer (no array, no record)
    from numba import types

    from hydro_ftc.core import batch
    simulate_compiled(load_scenario(scenarios_dir / 'case2.yaml', {'sim.duration_s': 0.002}))
    sigs = batch.compiled_core()['run_compiled'].nopython_signatures
    assert sigs and all(isinstance(s.return_type, types.Integer) for s in sigs)
