"""Property-based tests of the parameter parser (hypothesis).

Whatever the text of a ``--set`` or of a parameter file, the parser either returns a valid
result or raises :class:`ParameterError` (never another exception); every value inside a
spec's range round-trips through ``--set`` and through a YAML file; every value outside is
rejected with a message naming the key and the allowed range.
"""
import math

import pytest
import yaml
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from hydro_ftc.core.params import (SPECS, ParameterError, Scenario, load_scenario, parse_assignment,
                              read_ros_parameters)

FILE_SETTINGS = settings(max_examples=40, deadline=None,
                         suppress_health_check=[HealthCheck.function_scoped_fixture])
NUMERIC = sorted(k for k, s in SPECS.items() if s.kind in ('float', 'int'))
BOUNDED_BELOW = [k for k in NUMERIC if math.isfinite(SPECS[k].lo)]
BOUNDED_ABOVE = [k for k in NUMERIC if math.isfinite(SPECS[k].hi)]


def in_range(spec):
    """A strategy of values of ``spec``'s type inside its range."""
    if spec.kind == 'bool':
        return st.booleans()
    if spec.kind == 'str':
        return st.sampled_from(spec.choices) if spec.choices else st.text(max_size=20)
    if spec.kind == 'int':
        lo = int(spec.lo) + (1 if spec.lo_open else 0) if math.isfinite(spec.lo) else -10 ** 9
        hi = int(spec.hi) - (1 if spec.hi_open else 0) if math.isfinite(spec.hi) else 10 ** 9
        return st.integers(lo, hi)
    return st.floats(spec.lo if math.isfinite(spec.lo) else None,
                     spec.hi if math.isfinite(spec.hi) else None,
                     exclude_min=spec.lo_open, exclude_max=spec.hi_open,
                     allow_nan=False, allow_infinity=False)


def valid_pair():
    return st.sampled_from(sorted(SPECS)).flatmap(
        lambda k: st.tuples(st.just(k), in_range(SPECS[k])))


def yaml_scalar(value):
    """``value`` as YAML text (floats by repr, which the YAML 1.2 float rule reads back)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return yaml.safe_dump(value, default_style='"').strip()
    return repr(value)


def ros_file(flat):
    return {'/**': {'ros__parameters': flat}}


# --- --set -------------------------------------------------------------------------------

@settings(max_examples=150, deadline=None)
@given(st.text(max_size=80))
@example('fault.ct=[1,2')
@example('fault.ct=')
@example('fault.ct={a: [1, {b: 2}]}')
@example('plant.substeps=' + '9' * 5000)
@example('plant.m_kg=' + '[' * 1000)  # deeper than the recursive parser goes (~500)
@example('sim.duration_s=.nan')
@example('design.controller=!!python/object:os.system ls')
@example('plant.m_kg=\x00')
def test_set_text_gives_a_valid_pair_or_parameter_error(text):
    try:
        key, value = parse_assignment(text)
    except ParameterError as exc:
        assert str(exc).startswith('--set')
        return
    assert key in SPECS
    assert SPECS[key].check(value, 'test') == value


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(sorted(SPECS)), st.text(max_size=40))
def test_set_value_text_for_a_real_key(key, raw):
    try:
        got_key, value = parse_assignment(f'{key}={raw}')
    except ParameterError as exc:
        msg = str(exc)
        assert msg.startswith('--set') and repr(key) in msg
        return
    assert got_key == key
    assert SPECS[key].check(value, 'test') == value


@settings(max_examples=150, deadline=None)
@given(valid_pair())
def test_every_value_in_range_round_trips_through_set(pair):
    key, value = pair
    got_key, got = parse_assignment(f'{key}={yaml_scalar(value)}')
    assert got_key == key
    assert got == value and type(got) is type(SPECS[key].check(value, 'x'))


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(BOUNDED_BELOW).flatmap(lambda k: st.tuples(
    st.just(k), st.floats(max_value=SPECS[k].lo, exclude_max=not SPECS[k].lo_open,
                          allow_nan=False, allow_infinity=False))))
def test_values_below_the_range_are_rejected_naming_key_and_range(pair):
    key, value = pair
    spec = SPECS[key]
    assume(not (spec.kind == 'int' and float(value).is_integer() and value >= spec.lo
                and not spec.lo_open))
    with pytest.raises(ParameterError) as err:
        parse_assignment(f'{key}={value!r}')
    msg = str(err.value)
    assert repr(key) in msg
    assert spec.range_text() in msg or 'not an integer' in msg


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(BOUNDED_ABOVE).flatmap(lambda k: st.tuples(
    st.just(k), st.floats(min_value=SPECS[k].hi, exclude_min=not SPECS[k].hi_open,
                          allow_nan=False, allow_infinity=False))))
def test_values_above_the_range_are_rejected_naming_key_and_range(pair):
    key, value = pair
    spec = SPECS[key]
    with pytest.raises(ParameterError) as err:
        parse_assignment(f'{key}={value!r}')
    msg = str(err.value)
    assert repr(key) in msg
    assert spec.range_text() in msg or 'not an integer' in msg


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(NUMERIC), st.sampled_from(['.inf', '-.inf', '.nan', 'NaN', 'inf']))
def test_non_finite_values_are_rejected(key, raw):
    with pytest.raises(ParameterError, match=key.replace('.', r'\.')):
        parse_assignment(f'{key}={raw}')


# --- parameter files ---------------------------------------------------------------------

@FILE_SETTINGS
@given(valid_pair())
def test_every_value_in_range_round_trips_through_a_file(tmp_path, pair):
    key, value = pair
    path = tmp_path / 'one.yaml'
    group, name = key.split('.', 1)
    path.write_text(f'/**:\n  ros__parameters:\n    {group}:\n      {name}: '
                    f'{yaml_scalar(value)}\n', encoding='utf-8')
    flat = read_ros_parameters(path)
    assert SPECS[key].check(flat[key], str(path)) == value


@FILE_SETTINGS
@given(st.binary(max_size=300))
@example(b'\xff\xfe/**: {}')
@example(b'/**:\n  ros__parameters:\n    fault:\n      ct: 1.0e-7 \xff\n')
@example(b'[' * 1000)  # deeper than the recursive parser goes (~500)
@example(b'- 1\n- 2\n')
@example(b'')
@example(b'/**:\n  ros__parameters:\n    a: 1\n    a: 2\n')
def test_any_file_bytes_give_a_scenario_or_parameter_error(tmp_path, data):
    path = tmp_path / 'random.yaml'
    path.write_bytes(data)
    try:
        scenario = load_scenario(path)
    except ParameterError as exc:
        assert str(path) in str(exc)
        return
    assert isinstance(scenario, Scenario)


LEAVES = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(),
                   st.text(max_size=8), st.lists(st.integers(), max_size=3))
NAMES = st.sampled_from(sorted({p for k in SPECS for p in k.split('.')} | {'x', 'ros__parameters'}))


@FILE_SETTINGS
@given(st.recursive(LEAVES, lambda inner: st.dictionaries(NAMES, inner, max_size=4),
                    max_leaves=12))
def test_any_parameter_tree_gives_a_scenario_or_parameter_error(tmp_path, tree):
    path = tmp_path / 'tree.yaml'
    path.write_text(yaml.safe_dump(ros_file(tree)), encoding='utf-8')
    try:
        scenario = load_scenario(path)
    except ParameterError as exc:
        assert str(path) in str(exc)
        return
    assert isinstance(scenario, Scenario)


@FILE_SETTINGS
@given(st.sampled_from(sorted(SPECS)).flatmap(
    lambda k: st.tuples(st.just(k), LEAVES | in_range(SPECS[k]))))
def test_one_file_value_is_accepted_exactly_when_its_spec_accepts_it(tmp_path, pair):
    key, value = pair
    spec = SPECS[key]
    try:
        expected = spec.check(value, 'x')
    except ParameterError:
        expected = ParameterError
    path = tmp_path / 'value.yaml'
    group, name = key.split('.', 1)
    path.write_text(yaml.safe_dump(ros_file({group: {name: value}})), encoding='utf-8')
    try:
        got = getattr(getattr(load_scenario(path), group), name)
    except ParameterError as exc:
        msg = str(exc)
        assert str(path) in msg or 'must' in msg  # value error, or a cross-field rule
        if expected is ParameterError:
            assert repr(key) in msg
        return
    assert expected is not ParameterError and got == expected
