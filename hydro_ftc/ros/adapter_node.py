"""``adapter`` (``ros2 run hydro_ftc adapter``): a real driver's topics in the plant's place, as
``/plant``, the leader variant of the loop-node skeleton (issue 31). The rule, pure:
:mod:`hydro_ftc.core.adapter`; the contract: docs/identification.md section 5."""
from __future__ import annotations

import json
import sys
import time
from typing import Any, cast

from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Float64, Float64MultiArray, String

from ..core import mapping as mp, topics
from ..core.adapter import DriverCheck, LiveMapper, PublisherTrust, command_data, \
    live_mapping_of
from ..core.engine import validate
from ..core.node_params import startup_or_exit
from . import qos
from .diagnostics import Status, Updater
from .host import host
from .loop_node import LoopNode
from .messages import run_status_msg

NAME = 'adapter'
MSG_TYPES = {mp.JOINT_STATE: JointState, mp.FLUID_PRESSURE: FluidPressure, mp.FLOAT64: Float64,
             mp.FLOAT64_MULTI_ARRAY: Float64MultiArray}


class AdapterNode(LoopNode):
    """The adapter; ``stop`` completes with the exit code (2: the driver does not fit)."""
    NAME, LEADER = NAME, True
    EXPECTED_PUBLISHERS = {topics.COMMAND: topics.GRAPH_PUBLISHERS[topics.COMMAND]}

    def configure(self, values: dict) -> None:
        self.map, self.running = live_mapping_of(values), False  # main checked it
        self.n = None if values['continuous'] else self.scenario.n_samples
        self.live = LiveMapper(self.map, values['plant.ki_apv'],
                               values['adapter.max_age_s'] or None, self.n)
        self.check, self.trust = DriverCheck(self.live), PublisherTrust(self.traffic.expected)
        self.timeout_ns = values['command_timeout_s'] * 1e9
        self.pub_state = self.output(topics.STATE, peers=['controller', 'detector'])
        self.pub_status = self.create_publisher(String, topics.RUN_STATUS, qos.LATCHED)
        self.state_codec, self.cmd_codec = (self.codec(f) for f in (topics.STATE_FIELDS,
                                                                     topics.COMMAND_FIELDS))
        self.cmd = cast(mp.SignalMap, self.map.command)  # not None: live_mapping
        self.drv_type = MSG_TYPES[self.cmd.type_name]
        self.pub_drv = self.create_publisher(self.drv_type, self.cmd.topic, 10)
        self.sub_cmd = self.sample_input(topics.COMMAND, self._on_command, ['controller'])
        self.subs = {topic: self.create_subscription(
            MSG_TYPES[sigs[0].type_name], topic, self.inputs.wrap(
                topic, lambda msg, t=topic: self._on_driver(t, msg)), qos.DRIVER_SUB)
            for topic, sigs in self.live.by_topic.items()}
        self.diag_mark = 0  # ages.count at the last diagnostics: their ages are the period's
        Updater(self, 1.0 / values['diagnostics_rate_hz'], wrap=self.inputs.wrap).add(
            'hydro_ftc/adapter', self._diagnose)

    def _status(self, state: str, **fields: Any) -> None:
        self.pub_status.publish(run_status_msg(  # driver_stamp0_ns: sample 0's driver stamp
            state, run_id=self.run_id, n_samples=self.n, mode='realtime',
            sample=max(self.live.k, 0), driver_stamp0_ns=self.live.stamp0, **fields))

    def on_unique(self) -> None:
        self._status('waiting')
        self.run_config.publish()

    def _heard(self, topic: str, sub: Any) -> bool:  # only the run's publishers on the topic
        return self.trust.judge(topic, sub.get_publisher_count(), lambda: [
            i.node_name for i in self.get_publishers_info_by_topic(topic)], self.traffic.poll_topic)

    def _on_driver(self, topic: str, msg: Any) -> None:
        rec = self.live.on_message(topic, msg, time.monotonic_ns(),
                                   not self.running or self._heard(topic, self.subs[topic]))
        self.check.note(topic, time.monotonic())
        if rec is not None and self.running:
            self.pub_state.publish(self.state_codec.encode(*rec))

    def awaiting(self) -> list[str]:
        """What the driver has not shown yet (exit 2 once it shows it does not fit)."""
        try:
            return self.check.pending({t: ts[0] for t, ts in self.get_topic_names_and_types()})
        except mp.MappingError as exc:
            self._startup.timer.cancel()
            print(f'adapter: driver error: {exc}', file=sys.stderr, flush=True)
            self.stop.set_result(2)
            return ['a driver that fits the mapping']

    def on_connected(self) -> None:
        self.running = True  # the driver: the publishers on its topics at their first message
        self.live.start(time.monotonic_ns())
        self._status('running', t_s=0.0)
        self.create_timer(self.T, self.inputs.wrap('tick', self._tick), clock=self.steady)
        self.create_timer(1.0, self.inputs.wrap('progress', lambda: self._status(
            'running', t_s=self.live.k * self.T) if self.running else None), clock=self.steady)
        self.get_logger().info(f'graph and driver ({", ".join(self.live.by_topic)}) connected; '
                               f'run started, max_age_s {self.live.max_age_s:g}')

    def _tick(self) -> None:
        now = time.monotonic_ns()
        if self.running and self.n is not None and self.live.due(now) >= self.n:
            return self._end('done')
        silent = self.live.command_overdue(now, self.timeout_ns) if self.running else None
        if silent is not None:
            self.get_logger().error(f'no valid command for {silent:.3f} s at sample {self.live.k}: '
                                    '0 V sent to the driver')
            self._drive(0.0)

    def _drive(self, raw: float) -> None:
        self.pub_drv.publish(self.drv_type(data=command_data(self.cmd, raw)))

    def _on_command(self, data: bytes) -> None:
        self._drive(self.live.take_command(
            validate(topics.COMMAND_RECORD, self.cmd_codec.decode(data), self.T),
            self._heard(topics.COMMAND, self.sub_cmd), time.monotonic_ns()))

    def _diagnose(self, st: Status) -> None:
        strays = self.traffic.as_text()
        st.summary(*((Status.ERROR, f'publishers not of this graph: {strays}') if strays else
                     (Status.OK, 'running' if self.running else 'waiting for the graph')))
        stats, self.diag_mark = self.live.stats(since=self.diag_mark), self.live.ages.count
        for key, value in [*dict(stats, sample=self.live.k).items(),
                           *self.input_values()]:
            st.add(key, value)

    def leaving(self) -> None:
        """Stopped by a signal (``host.Hosted.stop_early``): the run ends here."""
        self._end('done')

    def _end(self, state: str, code: int = 0) -> None:
        if self.running:  # an adapter that never ran drives nothing and ends no run
            self.running = False
            self._drive(0.0)
            stats = dict(self.live.stats(), samples=self.live.k + 1, strays=self.traffic.as_dict())
            self._status(state, last_sample=self.live.k, t_s=self.live.k * self.T, summary=stats)
            print('HYDRO_FTC_ADAPTER ' + json.dumps(stats), flush=True)
            self.await_acks(self.pub_status)
        self.stop.set_result(code)


def main(args: list[str] | None = None) -> None:
    """Console script ``adapter``: the mapping is checked before ROS starts (exit 2)."""
    argv = list(sys.argv if args is None else args)
    try:
        live_mapping_of(startup_or_exit(NAME, argv))
    except mp.MappingError as exc:
        print(f'adapter: mapping error: {exc}', file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    raise SystemExit(host([NAME], argv, label=NAME, classes={NAME: AdapterNode}))


if __name__ == '__main__':
    main()
