"""``/controller``: NRC/FTC (:class:`hydro_ftc.controller.Controller`) as a node.

For sample k it needs the state of sample k (``/hydro/state``) and the detector flag I_m of
sample k-1 (``/hydro/detector_status``; none for k = 0), exactly as
:func:`hydro_ftc.simulator.simulate` feeds ``Controller.compute``. lockstep: both are buffered by
sample index and sample k is computed once both are there (in order). realtime: each state is
computed at once with the latest flag received. Publishes ``/hydro/command``
(:data:`~hydro_ftc.topics.COMMAND_FIELDS`) per sample and ``/hydro/controller_status``
(:data:`~hydro_ftc.topics.CONTROLLER_STATUS_FIELDS`, one row per sample) every ``batch``
samples in the batched layout (the remaining rows when the run ends).

Start-up: the state subscription is created only once ``/hydro/command`` is matched with the
plant (and the observers) and ``/hydro/detector_status`` with the detector, so the plant -
which waits for the controller's state subscription - cannot start before the controller can
hear and be heard.
"""
from __future__ import annotations

from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from .. import topics
from ..simulator import build_components
from . import qos
from .graph import RunFollower, missing_publishers, missing_subscribers, run_node
from .messages import BatchPacker, RawCodec
from .params import ParameterGuard, current_values, declare, observer_names, \
    overrides_for_node, scenario_of

NAME = 'controller'
I_M = topics.field_index(topics.DETECTOR_STATUS_FIELDS, 'i_m')


class ControllerNode(RunFollower, Node):
    """The controller node; ``stop`` completes with the exit code at the end of the run."""

    def __init__(self, values):
        super().__init__(NAME, parameter_overrides=overrides_for_node(values))
        declare(self, NAME, values)
        values = current_values(self, NAME)
        self.scenario = scenario_of(values)
        self.guard = ParameterGuard(self, NAME)
        self.mode = values['mode']
        self.observers = observer_names(values)
        _, self.controller, _, _ = build_components(self.scenario)

        self.pub_cmd = self.create_publisher(Float64MultiArray, topics.COMMAND, qos.SAMPLE_PUB)
        self.pub_ctl = self.create_publisher(Float64MultiArray, topics.CONTROLLER_STATUS,
                                             qos.SAMPLE_PUB)
        self.sub_det = self.create_subscription(Float64MultiArray, topics.DETECTOR_STATUS,
                                                self._on_detector, qos.SAMPLE_SUB, raw=True)
        self.sub_state = None
        # hot path: state, detector status and command travel as serialized bytes
        self.state_codec = RawCodec(topics.STATE_FIELDS)
        self.det_codec = RawCodec(topics.DETECTOR_STATUS_FIELDS)
        self.cmd_codec = RawCodec(topics.COMMAND_FIELDS)
        self.ctl_packer = BatchPacker(topics.CONTROLLER_STATUS_FIELDS, values['batch'])

        self.states = {}       # lockstep: sample -> state data
        self.flags = {}        # lockstep: sample -> I_m
        self.next_k = 0
        self.latest_flag = False
        self.latest_flag_k = -1
        self.computed = 0
        self._follow_run(values['startup_timeout_s'])

    def _missing(self):
        obs = self.observers
        return (missing_subscribers(self, self.pub_cmd, topics.COMMAND, ['plant'] + obs)
                + missing_subscribers(self, self.pub_ctl, topics.CONTROLLER_STATUS, obs)
                + missing_publishers(self, self.sub_det, topics.DETECTOR_STATUS,
                                     ['detector']))

    def _connect(self):
        self.sub_state = self.create_subscription(Float64MultiArray, topics.STATE,
                                                  self._on_state, qos.SAMPLE_SUB, raw=True)
        self.get_logger().info(f'{self.mode}: outputs matched; subscribed to {topics.STATE}')

    # --- inputs ---------------------------------------------------------------------------
    def _on_state(self, data):
        d = self.state_codec.decode(data)
        if self.mode == 'realtime':
            self._compute(d, self.latest_flag)
            return
        k = int(d[0])
        if k < self.next_k:
            return  # duplicate
        self.states[k] = d
        self._drain()

    def _on_detector(self, data):
        d = self.det_codec.decode(data)
        k = int(d[0])
        flag = d[I_M] > 0.5
        if k > self.latest_flag_k:
            self.latest_flag, self.latest_flag_k = flag, k
        if self.mode == 'lockstep' and k >= self.next_k - 1:
            self.flags[k] = flag
            self._drain()

    def _drain(self):
        states, flags = self.states, self.flags
        while True:
            k = self.next_k
            d = states.get(k)
            if d is None:
                return
            if k == 0:
                flag = False
            elif (k - 1) in flags:
                flag = flags.pop(k - 1)
            else:
                return
            del states[k]
            self._compute(d, flag)
            self.next_k = k + 1

    def _compute(self, d, flag_prev):
        k, t = d[0], d[1]
        out = self.controller.compute(t, d[2], d[3], d[4], d[5], d[6], flag_prev)
        self.pub_cmd.publish(self.cmd_codec.encode(k, t, out.u_v))
        status = self.ctl_packer.add(
            k, t, out.theta_hat, out.leak_lpm_est, out.z1_m, out.z2_mps, out.z3_n,
            out.u_unsat_v, 1.0 if out.ftc_active else 0.0)
        if status is not None:
            self.pub_ctl.publish(status)
        self.computed += 1
        if self.mode == 'realtime':
            self.next_k = int(k) + 1

    # --- end of run -----------------------------------------------------------------------
    def _caught_up(self, last):
        return self.next_k > last

    def _end_of_run(self):
        self.get_logger().info(
            f'end of run: computed {self.computed} samples; slow-path decodes: state '
            f'{self.state_codec.fallbacks}, detector status {self.det_codec.fallbacks}')
        status = self.ctl_packer.flush()
        if status is not None:
            self.pub_ctl.publish(status)
        return (self.pub_cmd, self.pub_ctl)


def main(args=None):
    """Console script ``controller``."""
    raise SystemExit(run_node(ControllerNode, NAME, args))


if __name__ == '__main__':
    main()
