"""Node parameters: descriptors, start-up validation (exit 2 with the ParameterError text) and
run-time rejection of bad values (the node keeps running with the old value)."""
import signal
import subprocess
import sys
import time

import pytest

from graph_support import ROOT, start_node, write_scenario
from hydro_ftc.core.params import SPECS, ParameterError, defaults_file
from hydro_ftc.core.node_params import NODE_GROUPS, load_node_values, node_parameter_names
from hydro_ftc.ros.params import descriptor


def ros_args(*files, params=()):
    out = ['node', '--ros-args']
    for f in files:
        out += ['--params-file', str(f)]
    for p in params:
        out += ['-p', p]
    return out


def test_load_node_values_merges_files_and_accepts_int_for_float(tmp_path):
    f = write_scenario(tmp_path / 's.yaml', 'case1.yaml', {'plant.m_kg': 40, 'sim.duration_s': 2})
    values = load_node_values('plant', ros_args(defaults_file(), f,
                                                params=['fault.t_f_s:=1.5', 'mode:=realtime']))
    assert values['plant.m_kg'] == 40.0 and isinstance(values['plant.m_kg'], float)
    assert values['fault.ct'] == 4.5e-7 and values['fault.t_f_s'] == 1.5
    assert values['mode'] == 'realtime'
    assert set(values) == set(node_parameter_names('plant'))
    assert not any(k.startswith('design.') for k in values)  # the plant does not use them


@pytest.mark.parametrize('overrides, words', [
    ({'plant.m_kg': -1.0}, ['plant.m_kg', '-1.0', '(0, inf]']),
    ({'plnt.m_kg': 1.0}, ['plnt.m_kg', 'not a hydro_ftc parameter', 'did you mean']),
    ({'plant.fs_n': 10.0}, ['plant.fs_n', 'plant.fc_n']),
    ({'fault.ct': 'big'}, ['fault.ct', "'big'"]),
])
def test_load_node_values_rejects(tmp_path, overrides, words):
    f = write_scenario(tmp_path / 'bad.yaml', None, overrides)
    with pytest.raises(ParameterError) as err:
        load_node_values('plant', ros_args(f))
    text = str(err.value)
    for w in words:
        assert w in text
    if 'plant.fs_n' not in overrides:
        assert str(f) in text


def test_descriptors_carry_unit_range_and_read_only():
    d = descriptor(SPECS['fault.ct'], read_only=False)
    assert 'm^3/(s*sqrt(Pa))' in d.description and '[0, 0.001]' in d.description
    assert d.floating_point_range[0].from_value == 0.0
    assert d.floating_point_range[0].to_value == 1e-3
    assert not d.read_only
    d = descriptor(SPECS['plant.m_kg'], read_only=True)
    assert d.read_only and not d.floating_point_range  # (0, inf]: no finite range
    d = descriptor(SPECS['plant.substeps'], read_only=True)
    assert d.integer_range[0].from_value == 1
    for name in NODE_GROUPS:
        assert node_parameter_names(name)


@pytest.mark.parametrize('node', ['plant', 'controller', 'detector'])
def test_node_exits_2_on_bad_parameter_file(tmp_path, node):
    f = write_scenario(tmp_path / 'bad.yaml', None, {'plant.m_kg': -3.0})
    proc = start_node(node, '--params-file', str(defaults_file()), '--params-file', str(f))
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 2
    assert 'plant.m_kg' in out and str(f) in out and '-3.0' in out


def test_launcher_rejects_bad_scenario(tmp_path):
    f = write_scenario(tmp_path / 'bad.yaml', None, {'fault.ct': -1.0})
    proc = subprocess.run([sys.executable, '-m', 'hydro_ftc.app.run', str(f), '--out',
                           str(tmp_path / 'out'), '--no-record'], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert 'fault.ct' in proc.stderr and str(f) in proc.stderr


def _call(future, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert future.done(), 'parameter service did not answer'
    return future.result()


@pytest.mark.probe(name='param_tester')
def test_running_plant_rejects_bad_values_and_keeps_running(tmp_path, probe):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    scen = write_scenario(tmp_path / 's.yaml', 'fault_free.yaml', {'sim.duration_s': 2.0})
    # Alone, the plant waits for controller and detector: a running node to talk to.
    proc = start_node('plant', '--params-file', str(defaults_file()), '--params-file',
                      str(scen), '-p', 'startup_timeout_s:=600.0', env=probe.env)
    try:
        client = AsyncParameterClient(probe.node, '/plant')
        assert client.wait_for_services(timeout_sec=120.0)

        res = _call(client.set_parameters([Parameter('fault.ct', value=-1.0)])).results[0]
        assert not res.successful
        assert 'fault.ct' in res.reason and '0.001' in res.reason  # key and range

        res = _call(client.set_parameters([Parameter('fault.mu', value=0.0)])).results[0]
        assert not res.successful
        assert "'fault.mu'" in res.reason and '(0, inf]' in res.reason  # ParameterError text

        res = _call(client.set_parameters([Parameter('plant.m_kg', value=1.0)])).results[0]
        assert not res.successful  # read-only

        got = _call(client.get_parameters(['fault.ct', 'fault.mu', 'plant.m_kg'])).values
        assert [v.double_value for v in got] == [0.0, 10.0, 40.0]  # old values kept
        assert proc.poll() is None

        res = _call(client.set_parameters([Parameter('fault.ct', value=4.5e-7)])).results[0]
        assert res.successful, res.reason
        got = _call(client.get_parameters(['fault.ct'])).values
        assert got[0].double_value == 4.5e-7

        desc = _call(client.describe_parameters(['fault.ct'])).descriptors[0]
        assert desc.floating_point_range[0].to_value == 1e-3 and not desc.read_only
        assert proc.poll() is None
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
