"""``/controller``: the controller stage (:class:`hydro_ftc.core.engine.ControllerStage`, NRC/FTC of
eqs (34), (47)) as a node.

For sample k it needs the state of sample k (``/hydro/state``) and the detector flag I_m of
sample k-1 (``/hydro/detector_status``; none for k = 0), exactly as
:class:`hydro_ftc.core.engine.ClosedLoop` feeds it. lockstep: both are buffered by sample index
(:class:`hydro_ftc.core.engine.LockstepInputs`) and sample k is computed once both are there (in
order). realtime: each state is computed at once with the latest flag received. Publishes
``/hydro/command`` (:data:`~hydro_ftc.core.topics.COMMAND_RECORD`) per sample and
``/hydro/controller_status`` (:data:`~hydro_ftc.core.topics.CONTROLLER_STATUS_RECORD`, one row per
sample) every ``batch`` samples in the batched layout (the remaining rows when the run ends),
and ``/diagnostics`` (OK; WARN when inputs were rejected; STALE when no state came for
``stale_after_s`` during a run).

Every input is validated (:func:`hydro_ftc.core.engine.validate`) and must fall in the expected
sample window; a rejected input is counted and reported, never computed with, and the command
is always finite.

Start-up: the state subscription is created only once ``/hydro/command`` is matched with the
plant (and the observers) and ``/hydro/detector_status`` with the detector, so the plant -
which waits for the controller's state subscription - cannot start before the controller can
hear and be heard.
"""
from __future__ import annotations

from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from ..core import topics
from ..core.engine import ControllerStage, InvalidRecord, LockstepInputs, check_window, validate
from . import qos
from .graph import RunFollower, missing_publishers, missing_subscribers, run_node
from .messages import BatchPacker, RawCodec
from .run_config import RunConfigPublisher
from .params import ParameterGuard, current_values, declare, observer_names, \
    overrides_for_node, scenario_of

NAME = 'controller'
REALTIME_WINDOW = 60_000
"""realtime: a state may be at most this many samples ahead of the last one (a 60 s stall)."""


class ControllerNode(RunFollower, Node):
    """The controller node; ``stop`` completes with the exit code at the end of the run."""

    def __init__(self, values):
        super().__init__(NAME, parameter_overrides=overrides_for_node(values))
        declare(self, NAME, values)
        values = current_values(self, NAME)
        self.scenario = scenario_of(values)
        self.guard = ParameterGuard(self, NAME)
        self.run_config = RunConfigPublisher(self, NAME)  # the parameters, in any bag
        self.mode = values['mode']
        self.observers = observer_names(values)
        self.T = self.scenario.sim.control_period_s
        self.stage = ControllerStage(self.scenario)

        self.pub_cmd = self.create_publisher(Float64MultiArray, topics.COMMAND, qos.SAMPLE_PUB)
        self.pub_ctl = self.create_publisher(Float64MultiArray, topics.CONTROLLER_STATUS,
                                             qos.SAMPLE_PUB)
        self._init_health(values)
        self.sub_det = self.create_subscription(
            Float64MultiArray, topics.DETECTOR_STATUS,
            self.inputs.wrap(topics.DETECTOR_STATUS, self._on_detector), qos.SAMPLE_SUB,
            raw=True)
        self.sub_state = None
        # hot path: state, detector status and command travel as serialized bytes
        self.state_codec = RawCodec(topics.STATE_FIELDS)
        self.det_codec = RawCodec(topics.DETECTOR_STATUS_FIELDS)
        self.cmd_codec = RawCodec(topics.COMMAND_FIELDS)
        self.ctl_packer = BatchPacker(topics.CONTROLLER_STATUS_FIELDS, values['batch'])

        self.lockstep = LockstepInputs()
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
        self.sub_state = self.create_subscription(
            Float64MultiArray, topics.STATE, self.inputs.wrap(topics.STATE, self._on_state),
            qos.SAMPLE_SUB, raw=True)
        self.get_logger().info(f'{self.mode}: outputs matched; subscribed to {topics.STATE}')

    # --- inputs ---------------------------------------------------------------------------
    def _on_state(self, data):
        state = validate(topics.STATE_RECORD, self.state_codec.decode(data), self.T)
        self._state_seen()
        if self.mode == 'realtime':
            k = int(state.sample)
            if k < self.next_k:
                raise InvalidRecord('duplicate', f'state of sample {k} after {self.next_k - 1}')
            check_window(topics.STATE_RECORD, k, self.next_k, self.next_k + REALTIME_WINDOW)
            self._compute(state, self.latest_flag)
            return
        self.lockstep.add_state(state)
        self._drain()

    def _on_detector(self, data):
        det = validate(topics.DETECTOR_STATUS_RECORD, self.det_codec.decode(data), self.T)
        k = int(det.sample)
        flag = det.i_m > 0.5
        if self.mode == 'lockstep':
            self.lockstep.add_flag(k, flag)
            self._drain()
        elif k <= self.latest_flag_k or k > self.next_k + REALTIME_WINDOW:
            raise InvalidRecord('window', f'detector status of sample {k}; latest '
                                          f'{self.latest_flag_k}, next state {self.next_k}')
        if k > self.latest_flag_k:
            self.latest_flag, self.latest_flag_k = flag, k

    def _drain(self):
        for state, flag_prev in self.lockstep.ready():
            self._compute(state, flag_prev)

    def _compute(self, state, flag_prev):
        command, status = self.stage.compute(state, flag_prev)
        self.pub_cmd.publish(self.cmd_codec.encode(*command))
        batch = self.ctl_packer.add(*status)
        if batch is not None:
            self.pub_ctl.publish(batch)
        self.computed += 1
        self.next_k = int(state.sample) + 1

    # --- health and end of run -------------------------------------------------------------
    def _health_values(self):
        return [('computed', self.computed), ('next_sample', self.next_k),
                ('theta_hat', f'{self.stage.controller.theta_hat:.6g}'),
                ('non_finite_outputs', self.stage.non_finite)]

    def _caught_up(self, last):
        return self.next_k > last

    def _end_of_run(self):
        self.get_logger().info(
            f'end of run: computed {self.computed} samples; rejected inputs: '
            f'{self.inputs.as_text() or "none"}; slow-path decodes: state '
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
