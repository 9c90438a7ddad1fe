"""Schema text, type hashes and QoS serialisation of the bag layer (no DDS needed)."""
import re

import pytest
import yaml

from hydro_ftc.bag import qos, schema

SEP = '=' * 80


def _blocks(text):
    """{type in MSG: line: definition} of a schema text (root under key None)."""
    parts = text.split('\n' + SEP + '\n')
    out = {None: parts[0]}
    for part in parts[1:]:
        head, _, body = part.partition('\n')
        assert head.startswith('MSG: ')
        out[head[5:]] = body
    return out


def test_float64multiarray_has_layout_and_dimension():
    text = schema.message_definition('std_msgs/msg/Float64MultiArray')
    assert text.count(f'{SEP}\nMSG: std_msgs/MultiArrayLayout\n') == 1
    assert text.count(f'{SEP}\nMSG: std_msgs/MultiArrayDimension\n') == 1
    blocks = _blocks(text)
    assert 'float64[]' in blocks[None] and 'MultiArrayLayout' in blocks[None]
    assert 'MultiArrayDimension[] dim' in blocks['std_msgs/MultiArrayLayout']
    assert 'string label' in blocks['std_msgs/MultiArrayDimension']


def test_nested_dependencies_once_each():
    text = schema.message_definition('diagnostic_msgs/msg/DiagnosticArray')
    names = re.findall(r'^MSG: (\S+)$', text, flags=re.M)
    assert sorted(names) == sorted(set(names))
    assert set(names) == {'std_msgs/Header', 'builtin_interfaces/Time',
                          'diagnostic_msgs/DiagnosticStatus', 'diagnostic_msgs/KeyValue'}
    clock = schema.message_definition('rosgraph_msgs/Clock')  # short form accepted
    assert 'MSG: builtin_interfaces/Time' in clock
    assert schema.message_definition('std_msgs/msg/Bool').strip().endswith('bool data')


def test_dependency_parser_skips_primitives_and_constants():
    text = ('# comment Foo bar\nint32 A=1\nstring<=8 name\nuint8[4] raw\nFoo[] foos  # x\n'
            'other_pkg/Bar bar\nother_pkg/msg/Baz baz\nbuiltin_interfaces/Time[<=3] t\n')
    assert schema.msg_dependencies(text, 'my_pkg') == [
        'my_pkg/Foo', 'other_pkg/Bar', 'other_pkg/Baz', 'builtin_interfaces/Time']


def test_unknown_type_raises():
    with pytest.raises(schema.DefinitionNotFoundError):
        schema.message_definition('no_such_pkg/msg/Nothing')
    with pytest.raises(ValueError):
        schema.split_type_name('not a type')
    assert schema.type_description_hash('no_such_pkg/msg/Nothing') == ''


@pytest.mark.parametrize('type_name', ['std_msgs/msg/Float64MultiArray', 'std_msgs/msg/Bool',
                                       'rosgraph_msgs/msg/Clock',
                                       'diagnostic_msgs/msg/DiagnosticArray'])
def test_type_hash_matches_rosbags(type_name):
    """The installed RIHS01 hash equals the one rosbags computes independently."""
    from rosbags.typesys import Stores, get_typestore
    digest = schema.type_description_hash(type_name)
    assert re.fullmatch(r'RIHS01_[0-9a-f]{64}', digest)
    assert digest == get_typestore(Stores.ROS2_JAZZY).hash_rihs01(type_name)


def test_qos_forms():
    profile = qos.profile_from_qos({'history': 1, 'depth': 7, 'reliability': 2,
                                    'durability': 1, 'deadline': 5_000_000_001})
    assert profile['history'] == 'keep_last'
    assert profile['reliability'] == 'best_effort'
    assert profile['durability'] == 'transient_local'
    assert profile['deadline'] == {'sec': 5, 'nsec': 1}
    assert profile['lifespan'] == {'sec': qos.INFINITE_S, 'nsec': qos.INFINITE_NS}
    text = qos.profiles_to_yaml([profile])
    assert yaml.safe_load(text) == [profile]
    assert qos.normalize_profiles(text) == [profile]
    assert qos.profiles_to_yaml(None) == '' and qos.normalize_profiles('') == []


def test_qos_from_rclpy_profile():
    from rclpy.qos import DurabilityPolicy, QoSProfile
    profile = qos.profile_from_qos(QoSProfile(depth=100,
                                              durability=DurabilityPolicy.TRANSIENT_LOCAL))
    assert profile['depth'] == 100 and profile['durability'] == 'transient_local'
    assert profile['reliability'] == 'reliable' and profile['history'] == 'keep_last'
