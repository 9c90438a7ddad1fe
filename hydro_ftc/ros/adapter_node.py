"""``adapter``: a real driver's topics in the plant's place, under its name ``/plant`` (issue 31;
the contract: docs/identification.md section 5). The rule is :mod:`hydro_ftc.core.adapter`.

``ros2 run hydro_ftc adapter --ros-args --params-file MODEL.yaml --params-file
config/adapter.yaml -p adapter.mapping_file:=MAP.yaml``. Driver messages go to
``LiveMapper.on_message``; a 1/T steady-clock tick publishes ``LiveMapper.sample`` on
``/hydro/state`` with the run token, or nothing when a signal is older than ``max_age_s`` (a gap:
the detector's "no decision", never a fault); a valid ``/hydro/command`` of this run goes to the
driver's command topic in its unit; none for ``command_timeout_s``: 0 V once, ERROR logged. At
start (exit 2, one line naming the signal): ``live_mapping``, then ``DriverCheck`` (types on the
graph, rates, plausible values) before the run starts. The end (``continuous: false`` after
``sim.duration_s``, or a stop signal): 0 V, run status ``done``, a ``HYDRO_FTC_ADAPTER`` JSON line
(``LiveMapper.stats``: signal ages, missing samples, late commands)."""
from __future__ import annotations

import json
import secrets
import sys
import time
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64, Float64MultiArray, String

from ..core import mapping as mp
from ..core import topics
from ..core.adapter import DriverCheck, LiveMapper, live_mapping
from ..core.engine import InvalidRecord, validate
from ..core.traffic import MAX_MESSAGE_BYTES, run_token
from . import qos
from .host import host
from .input_gate import InputGuard
from .messages import RawCodec, run_status_msg
from .params import declare, overrides_for_node, startup_or_exit
from .peers import missing_observers, missing_publishers, steady_clock, wait_all_acked
from .startup import StartupWait

NAME = 'adapter'
MSG_TYPES = {mp.JOINT_STATE: JointState, mp.FLUID_PRESSURE: FluidPressure, mp.FLOAT64: Float64,
             mp.FLOAT64_MULTI_ARRAY: Float64MultiArray}
DRIVER_SUB = QoSProfile(depth=qos.SAMPLE_SUB_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
"""Driver topics: best effort matches a reliable or a sensor-data writer; no graph lease."""


def mapping_or_exit(values: dict) -> mp.SignalMapping:
    try:
        return live_mapping(values['adapter.mapping_file'], values['sim.control_period_s'],
                            values['mode'])
    except mp.MappingError as exc:
        print(f'adapter: mapping error: {exc}', file=sys.stderr, flush=True)
        raise SystemExit(2) from None


class AdapterNode(Node):
    """The adapter; ``stop`` completes with the exit code (2: the driver does not fit)."""

    def __init__(self, values: dict) -> None:
        super().__init__('plant', parameter_overrides=overrides_for_node(values))
        declare(self, NAME, values)
        self.map, self.T = mapping_or_exit(values), values['sim.control_period_s']
        self.k, self.running = -1, False
        self.n = None if values['continuous'] else round(values['sim.duration_s'] / self.T)
        self.live = LiveMapper(self.map, values['plant.ki_apv'],
                               values['adapter.max_age_s'] or None)
        self.check, self.stop, self.inputs = DriverCheck(self.live), Future(), InputGuard(self)
        self.run_id = secrets.token_hex(16)
        self.codec = RawCodec(topics.STATE_FIELDS, run_token(self.run_id))
        self.cmd_codec = RawCodec(topics.COMMAND_FIELDS, run_token(self.run_id))
        self.timeout_ns = values['command_timeout_s'] * 1e9
        self.last_cmd, self.failsafe = -1, False
        self.pub_state = self.create_publisher(Float64MultiArray, topics.STATE, qos.SAMPLE_PUB)
        self.pub_status = self.create_publisher(String, topics.RUN_STATUS, qos.LATCHED)
        self.create_publisher(String, topics.RUN_ID_TOPIC_PREFIX + self.run_id, qos.LATCHED)
        cmd = self.map.command
        assert cmd is not None  # live_mapping
        self.cmd = cmd
        self.pub_drv = self.create_publisher(MSG_TYPES[cmd.type_name], cmd.topic, 10)
        self.sub_cmd = self.create_subscription(
            Float64MultiArray, topics.COMMAND,
            self.inputs.wrap(topics.COMMAND, self._on_command, MAX_MESSAGE_BYTES),
            qos.SAMPLE_SUB, raw=True)
        for topic, sigs in self.live.by_topic.items():
            self.create_subscription(MSG_TYPES[sigs[0].type_name], topic, self.inputs.wrap(
                topic, lambda msg, t=topic: self._on_driver(t, msg)), DRIVER_SUB)
        self._startup = StartupWait(
            self, self._missing, self._start, lambda: self._end('aborted', 1),
            values['startup_timeout_s'], on_refused=lambda: self.stop.set_result(1),
            on_unique=lambda: self._status('waiting'))
        self.get_logger().info(f'{self.map.source}: driver topics {", ".join(self.live.by_topic)}'
                               f'; max_age_s {self.live.max_age_s:g}')

    def _status(self, state: str, **fields: Any) -> None:
        self.pub_status.publish(run_status_msg(state, run_id=self.run_id, n_samples=self.n,
                                               mode='realtime', sample=max(self.k, 0), **fields))

    def _on_driver(self, topic: str, msg: Any) -> None:
        self.live.on_message(topic, msg, time.monotonic_ns())
        self.check.note(topic, time.monotonic())

    def _missing(self) -> list:
        try:
            driver = self.check.pending({t: ts[0] for t, ts in self.get_topic_names_and_types()})
        except mp.MappingError as exc:
            self._startup.timer.cancel()
            print(f'adapter: driver error: {exc}', file=sys.stderr, flush=True)
            self.stop.set_result(2)
            return ['a driver that fits the mapping']
        return (driver + missing_observers(self, [(self.pub_state, topics.STATE)],
                                           ['controller', 'detector'])
                + missing_publishers(self, self.sub_cmd, topics.COMMAND, ['controller']))

    def _start(self) -> None:
        self.running, self.k, self.t0 = True, 0, time.monotonic_ns()
        self.last_cmd_ns = self.t0
        self._status('running', t_s=0.0)
        self.create_timer(self.T, self.inputs.wrap('tick', self._tick), clock=steady_clock())
        self.create_timer(1.0, self.inputs.wrap('progress', self._progress), clock=steady_clock())
        self.get_logger().info('graph and driver connected; run started')

    def _progress(self) -> None:
        if self.running:
            self._status('running', t_s=self.k * self.T)

    def _tick(self) -> None:
        now = time.monotonic_ns()
        due = (now - self.t0) // round(self.T * 1e9)
        if not self.running or due <= self.k:
            return
        self.k = due
        if self.n is not None and due >= self.n:
            return self._end('done')
        rec = self.live.sample(due, now)
        if rec is not None:
            self.pub_state.publish(self.codec.encode(*rec))
        if not self.failsafe and now - self.last_cmd_ns > self.timeout_ns:
            self.failsafe = True
            self.get_logger().error(f'no valid command for {(now - self.last_cmd_ns) * 1e-9:.3f}'
                                    f' s at sample {due}: 0 V sent to the driver')
            self._drive(0.0)

    def _drive(self, raw: float) -> None:
        self.pub_drv.publish(Float64(data=raw) if self.cmd.type_name == mp.FLOAT64 else
                             Float64MultiArray(data=[0.0] * (self.cmd.index or 0) + [raw]))

    def _on_command(self, data: bytes) -> None:
        cmd = validate(topics.COMMAND_RECORD, self.cmd_codec.decode(data), self.T)
        k = int(cmd.sample)
        if not self.running or not self.last_cmd < k <= self.k:
            raise InvalidRecord('window', f'command for sample {k} (answered up to '
                                          f'{self.last_cmd}, in progress {self.k})')
        self.last_cmd, self.last_cmd_ns, self.failsafe = k, time.monotonic_ns(), False
        self._drive(self.live.on_command(k, cmd.u_v, self.last_cmd_ns) or 0.0)

    def leaving(self) -> None:
        """Stopped by a signal (``host.Hosted.stop_early``): the run ends here."""
        self._end('done')

    def _end(self, state: str, code: int = 0) -> None:
        if self.stop.done():
            return
        self.running = False
        self._drive(0.0)
        stats = self.live.stats()
        self._status(state, last_sample=self.k - 1, t_s=self.k * self.T, summary=stats)
        print('HYDRO_FTC_ADAPTER ' + json.dumps(dict(stats, samples=self.k)), flush=True)
        wait_all_acked([self.pub_status, self.pub_state])
        self.stop.set_result(code)


def main(args: list[str] | None = None) -> None:
    """Console script ``adapter``: the mapping is checked before ROS starts (exit 2)."""
    argv = list(sys.argv if args is None else args)
    mapping_or_exit(startup_or_exit(NAME, argv))
    raise SystemExit(host([NAME], argv, label=NAME, classes={NAME: AdapterNode}))


if __name__ == '__main__':
    main()
