"""The adapter against hostile and careless users (issue 31): the stand-in driver
(test/live_driver.py), controller, detector and adapter as hand-started processes, and an
``intruder`` node in the test's process.

1. A stray publisher on ``/hydro/command`` that copied the run's token from the latched run
   status: none of its commands reaches the driver (the adapter rejects every command while a
   publisher other than the graph's /controller is on the topic - a message names no
   publisher - so the driver gets 0 V after ``command_timeout_s``), and /diagnostics names it.
2. A stray publisher on a driver topic (``ros2 topic pub`` of a pressure): never mixed into a
   state (the adapter takes no driver message while a second publisher is on the topic: no
   state, "no decision"), named on /diagnostics.
3. A second adapter on the domain: refused in one line, the first one's run goes on to its
   end."""
import json
import subprocess
import sys
import threading

import pytest

from driver_bag import CMD, EXAMPLE_MAP, PA
from graph_support import ROOT, Nodes, Probe, node_args, start_node, wait_for, write_scenario
from hydro_ftc.core import topics
from test_identify import EXCITATION, MOVED, NOISE

pytestmark = pytest.mark.graph
DURATION_S = 8.0
FORGED_V = 7.77
FORGED_PA = 9.9e6


class Intruder:
    """A plain rclpy node ``intruder`` in the probe's domain: it learns the run's token from
    the latched run status, records what the driver is sent and the adapter's /diagnostics;
    :meth:`forge_commands` / :meth:`forge_pressure` start its stray publishing."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile
        from std_msgs.msg import Float64, Float64MultiArray, String

        from hydro_ftc.ros import qos
        self.node = rclpy.create_node('intruder')
        self.sent_to_driver, self.diagnostics, self.token = [], [], None
        self.forging = None
        self.node.create_subscription(Float64, CMD, lambda m: self.sent_to_driver.append(
            m.data), QoSProfile(depth=1000))
        self.node.create_subscription(String, topics.RUN_STATUS, self._on_status, qos.LATCHED)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, lambda m: [
            self.diagnostics.append((s.level, s.message)) for s in m.status
            if s.name == 'hydro_ftc/adapter'], QoSProfile(depth=100))
        self.node.create_subscription(Float64MultiArray, topics.STATE, self._on_state,
                                      qos.OBSERVER_SUB)
        self.states = []
        self.cmd_pub = self.pa_pub = None
        self.node.create_timer(0.005, self._forge_pressure)  # once forge_pressure() is called
        from rclpy.task import Future

        from hydro_ftc.ros.spin import spin
        self.stop = Future()
        self.thread = threading.Thread(target=spin, args=(self.node,),
                                       kwargs={'stop_future': self.stop}, daemon=True)
        self.thread.start()

    def _on_status(self, msg):
        from hydro_ftc.core.traffic import run_token
        run_id = json.loads(msg.data).get('run_id')
        if isinstance(run_id, str):
            self.token = run_token(run_id)

    def _on_state(self, msg):
        from hydro_ftc.ros.messages import row_msg
        row = list(msg.data)
        self.states.append(row)
        if self.forging == 'command' and self.token is not None:
            k = row[0]  # its command for the sample, sent the moment the state is seen
            self.cmd_pub.publish(row_msg(topics.COMMAND_FIELDS, (k, k * 1e-3, FORGED_V),
                                         self.token))

    def forge_commands(self):
        from std_msgs.msg import Float64MultiArray

        from hydro_ftc.ros import qos
        self.cmd_pub = self.node.create_publisher(Float64MultiArray, topics.COMMAND,
                                                  qos.SAMPLE_PUB)
        self.forging = 'command'

    def forge_pressure(self):
        """``ros2 topic pub -r 200`` of a chamber pressure, stamped with its wall clock, from
        now on (its publisher joins a running graph)."""
        from sensor_msgs.msg import FluidPressure
        self.pa_pub = self.node.create_publisher(FluidPressure, PA, 10)
        self.forging = 'pressure'

    def _forge_pressure(self):
        if self.pa_pub is not None:
            from sensor_msgs.msg import FluidPressure
            msg = FluidPressure(fluid_pressure=FORGED_PA)
            msg.header.stamp = self.node.get_clock().now().to_msg()
            self.pa_pub.publish(msg)

    def close(self):
        self.stop.set_result(None)
        self.thread.join(timeout=10)
        self.node.destroy_node()


@pytest.fixture
def graph(tmp_path):
    """(probe, intruder, start): ``start()`` runs driver, controller, detector and adapter for
    :data:`DURATION_S` (realtime, Table 1's numbers) and returns the adapter's process."""
    probe = Probe(sample_topics=[topics.STATE], residuals=False)
    intruder = Intruder()
    params = write_scenario(tmp_path / 'graph.yaml', str(ROOT / EXCITATION),
                            {'sim.duration_s': DURATION_S})
    truth = write_scenario(tmp_path / 'truth.yaml', str(ROOT / EXCITATION), {
        **MOVED, **NOISE, 'plant.fe_n': 0.0, 'sim.duration_s': 3600.0, 'fault.ct': 0.0})
    adapter_args = node_args(params, '--params-file', str(ROOT / 'config' / 'adapter.yaml'),
                             '-p', f'adapter.mapping_file:={EXAMPLE_MAP}', continuous=False)
    with Nodes(probe.env) as nodes:
        def start():
            nodes.add('driver', subprocess.Popen(
                [sys.executable, 'test/live_driver.py', str(truth)], env=probe.env, cwd=ROOT,
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                start_new_session=True))
            nodes.start('controller', *node_args(params))
            nodes.start('detector', *node_args(params))
            return nodes.start('adapter', *adapter_args)
        start.adapter_args = adapter_args
        start.nodes = nodes
        yield probe, intruder, start
    intruder.close()
    probe.close()


def running(probe):
    assert wait_for(lambda: len(probe.rows[topics.STATE]) > 200, timeout=120), \
        'no states from the adapter'


def ended(adapter):
    out, _ = adapter.communicate(timeout=DURATION_S + 120)
    assert adapter.returncode == 0, out[-3000:]
    return json.loads(out.split('HYDRO_FTC_ADAPTER ', 1)[1].splitlines()[0]), out


def named_on_diagnostics(intruder, topic):
    from diagnostic_msgs.msg import DiagnosticStatus
    wait_for(lambda: any('/intruder' in m for _, m in intruder.diagnostics), timeout=5)
    errors = [m for level, m in intruder.diagnostics if level == DiagnosticStatus.ERROR]
    assert any('/intruder' in m and topic in m for m in errors), intruder.diagnostics[-5:]


def test_1_a_stray_command_publisher_never_drives_the_actuator(graph):
    probe, intruder, start = graph
    adapter = start()
    running(probe)
    assert intruder.token is not None, 'the run status names the run'
    before = len(intruder.sent_to_driver)
    intruder.forge_commands()
    stats, out = ended(adapter)
    assert before > 100, 'the controller drove the driver before the intruder came'
    forged = [u for u in intruder.sent_to_driver if abs(u - FORGED_V) < 1e-9]
    assert not forged, f'{len(forged)} forged commands reached the driver'
    assert intruder.sent_to_driver[-1] == 0.0 and '0 V sent to the driver' in out
    assert stats['strays'] == {topics.COMMAND: ['/intruder']}, stats
    named_on_diagnostics(intruder, topics.COMMAND)


def test_2_a_stray_publisher_on_a_driver_topic_is_named_and_never_mixed_in(graph):
    probe, intruder, start = graph
    adapter = start()
    running(probe)
    intruder.forge_pressure()
    stats, _ = ended(adapter)
    p1 = topics.STATE_FIELDS.index('p1_pa')
    mixed = [r for r in probe.rows[topics.STATE] if r[p1] == FORGED_PA]
    assert not mixed, f'{len(mixed)} states hold the stray pressure'
    assert stats['strays'] == {PA: ['/intruder']}, stats
    named_on_diagnostics(intruder, PA)


def test_3_a_second_adapter_on_the_domain_is_refused_in_one_line(graph):
    probe, intruder, start = graph
    adapter = start()
    running(probe)
    second = start_node('adapter', *start.adapter_args, env=probe.env)
    start.nodes.add('second', second)
    out, _ = second.communicate(timeout=120)
    assert second.returncode == 1, out[-3000:]
    refusal = [line for line in out.splitlines() if 'refusing to start' in line]
    assert len(refusal) == 1 and 'another node named /plant is already' in refusal[0], out
    assert 'HYDRO_FTC_ADAPTER' not in out    # it never ran: it drove nothing, ended nothing
    stats, _ = ended(adapter)
    assert stats['samples'] > 0.5 * DURATION_S * 1e3 and not stats['strays'], stats
