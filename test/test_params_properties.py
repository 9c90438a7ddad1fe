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

from hydro_ftc.core.params import (SPECS, ParameterError, Scenario, check_relations, load_scenario,
                              parse_assignment, read_ros_parameters)

FILE_SETTINGS = settings(max_examples=40, deadline=None,
                         suppress_health_check=[HealthCheck.function_scoped_fixture])
NUMERIC = sorted(k for k, s in SPECS.items() if s.kind in ('float', 'int'))
BOUNDED_BELOW = [k for k in NUMERIC if math.isfinite(SPECS[k].lo)]
BOUNDED_ABOVE = [k for k in NUMERIC if math.isfinite(SPECS[k].hi)]
DEFAULT_FLAT = load_scenario().flat()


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


def spec_accepts(spec, value):
    """``(True, value as the spec's type)`` if a spec of this kind and range takes ``value``,
    else ``(False, None)`` - written here from the spec's declaration (kind, lo/hi and their
    openness, choices), not with Spec.check, the validator the parser calls."""
    if spec.kind == 'bool':
        return (True, value) if type(value) is bool else (False, None)
    if spec.kind == 'str':
        ok = type(value) is str and (not spec.choices or value in spec.choices)
        return (True, value) if ok else (False, None)
    if type(value) not in (int, float) or (type(value) is float and not math.isfinite(value)):
        return False, None
    if spec.kind == 'int':
        if type(value) is float and value != math.floor(value):
            return False, None
        value = int(value)
    else:
        if type(value) is int and abs(value) >= 2 ** 1024:   # no float of it
            return False, None
        value = float(value)
    lo_ok = value > spec.lo if spec.lo_open else value >= spec.lo
    hi_ok = value < spec.hi if spec.hi_open else value <= spec.hi
    return (True, value) if lo_ok and hi_ok else (False, None)


def assignment_texts():
    """``key=value`` texts of a real key: a value of its range, a value of any type, a
    number near its bounds, or random text - half of them or more parse."""
    def value_text(key):
        spec = SPECS[key]
        edge = [yaml_scalar(x) for x in (spec.lo, spec.hi) if math.isfinite(x)]
        return st.one_of(in_range(spec).map(yaml_scalar), LEAVES.map(yaml_scalar),
                         st.sampled_from(edge or ['0']), st.text(max_size=12))
    return st.sampled_from(sorted(SPECS)).flatmap(
        lambda k: value_text(k).map(lambda raw: f'{k}={raw}'))


def yaml_scalar(value):
    """``value`` as YAML text (floats by repr, which the YAML 1.2 float rule reads back)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return yaml.safe_dump(value, default_style='"').strip()
    if value is None:
        return 'null'
    if isinstance(value, float) and not math.isfinite(value):
        return '.nan' if value != value else ('.inf' if value > 0 else '-.inf')
    return repr(value)


def ros_file(flat):
    return {'/**': {'ros__parameters': flat}}


# --- --set -------------------------------------------------------------------------------

@settings(max_examples=150, deadline=None)
@given(st.text(max_size=80) | assignment_texts())
@example('fault.ct=1.0e-7')
@example('plant.substeps=4')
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
    assert spec_accepts(SPECS[key], value) == (True, value)
    assert type(value) is type(SPECS[key].default)


@settings(max_examples=150, deadline=None)
@given(assignment_texts())
def test_set_value_text_for_a_real_key(text):
    """A value text is taken exactly when the YAML scalar it reads as is one the key's spec
    takes (spec_accepts, not the parser's own validator), and then as that value."""
    key, raw = text.split('=', 1)
    try:
        scalar = yaml.load(raw, Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        scalar = ParameterError
    try:
        got_key, value = parse_assignment(text)
    except ParameterError as exc:
        msg = str(exc)
        assert msg.startswith('--set') and repr(key) in msg
        if scalar is not ParameterError and _plain_float_text(raw, scalar):
            assert spec_accepts(SPECS[key], scalar)[0] is False, (raw, scalar)
        return
    assert got_key == key
    ok, want = spec_accepts(SPECS[key], value)
    assert ok and value == want and type(value) is type(want)
    if _plain_float_text(raw, scalar):
        assert spec_accepts(SPECS[key], scalar) == (True, value)


def _plain_float_text(raw, scalar):
    """The text is one on which PyYAML (YAML 1.1) and the parser (YAML 1.2 floats) agree: a
    bool, a string of the choices, an int, or a float written with a dot and digits (1e-7
    is a string to PyYAML, a float to the parser)."""
    t = raw.strip()
    if isinstance(scalar, bool):
        return t in ('true', 'false')
    if isinstance(scalar, int):
        return t.lstrip('-').isdigit() and len(t) < 30
    if isinstance(scalar, float):
        return math.isfinite(scalar) and t == repr(scalar)
    return False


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


class _QuotedStrings(yaml.SafeDumper):
    """safe_dump, every string double-quoted (a string stays a string in any YAML)."""


_QuotedStrings.add_representer(
    str, lambda dumper, text: dumper.represent_scalar('tag:yaml.org,2002:str', text, style='"'))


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
@example(pair=('plant.fs_n', 1.0))        # in its range, below plant.fc_n: a cross-field rule
@example(pair=('plant.fs_n', 60.0))       # in its range and above plant.fc_n
@example(pair=('plant.y_max_m', 1.0))     # a rule that names another key (plant.v02_m3)
@example(pair=('design.a_f_n', '0E0'))    # a string, not the float YAML 1.2 reads in 0E0
def test_one_file_value_is_accepted_exactly_when_its_spec_accepts_it(tmp_path, pair):
    """Both ways: a value the spec takes (spec_accepts, written in this file) is loaded as
    that value unless a cross-field rule refuses it with the defaults (then the load fails
    with that rule's message); a value it does not take is refused naming the key."""
    key, value = pair
    ok, expected = spec_accepts(SPECS[key], value)
    rule = None
    if ok:
        flat = dict(DEFAULT_FLAT, **{key: expected})
        try:
            check_relations(flat, 'rule')
        except ParameterError as exc:
            rule = str(exc).split(': ', 1)[1]
    path = tmp_path / 'value.yaml'
    group, name = key.split('.', 1)
    # strings quoted: PyYAML writes '0E0' plain, which the loader's YAML 1.2 reads as a float
    path.write_text(yaml.dump(ros_file({group: {name: value}}), Dumper=_QuotedStrings),
                    encoding='utf-8')
    try:
        got = getattr(getattr(load_scenario(path), group), name)
    except ParameterError as exc:
        msg = str(exc)
        assert not ok or rule is not None, (key, value, msg)   # refused what the spec takes
        if rule is None:       # the value's own error names the key (a rule names its own)
            assert repr(key) in msg and str(path) in msg, msg
        else:
            assert rule in msg, msg
        return
    assert ok and rule is None, (key, value)                    # took what it must refuse
    assert got == expected and type(got) is type(expected)
