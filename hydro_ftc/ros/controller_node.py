"""``/controller``: the controller stage (:class:`hydro_ftc.core.engine.ControllerStage`, NRC/FTC
of eqs (34), (47)) as a loop node (:class:`~hydro_ftc.ros.loop_node.LoopNode`).

Sample k needs the state of sample k and the detector flag I_m of sample k-1 (none for k =
0), as :class:`hydro_ftc.core.engine.ClosedLoop` feeds it: lockstep buffers both by sample
index (:class:`hydro_ftc.core.engine.LockstepInputs`) and computes in order; realtime computes
each state at once with the latest flag. Publishes ``/hydro/command`` per sample (always
finite) and ``/hydro/controller_status`` rows (batched). Every input must carry the run's
token, be valid, fall in this node's sample window (lockstep the next sample, realtime up to
the plant's clock as seen from here) and be the first copy of its sample. Service
``~/reset_adaptation``: theta_hat := 0 from the next sample (its part of a repair).
"""
from __future__ import annotations

import time

from std_srvs.srv import Trigger

from ..core import topics
from ..core.engine import ControllerStage, InvalidRecord, LockstepInputs, validate
from ..core.isolation import adaptation_flag
from ..core.traffic import SampleLedger, window
from .host import run_node
from .loop_node import LoopNode
from .record_log import batch_rows

AHEAD_FLAGS = 1000
"""lockstep: detector statuses up to this many samples ahead of the window are held (rejected,
counted) in case no other copy comes (:meth:`ControllerNode._promote_ahead`)."""


class ControllerNode(LoopNode):
    """The controller: state k and I_m(k-1) in, command k out (:class:`LoopNode`)."""

    NAME = 'controller'
    EXPECTED_PUBLISHERS = {topics.STATE: {'plant'}, topics.DETECTOR_STATUS: {'detector'}}

    def configure(self, values: dict) -> None:
        """The stage; /hydro/command (lockstep: its log), /hydro/controller_status, the codecs;
        the detector status input, the lockstep buffers, ~/reset_adaptation."""
        self.batch = batch_rows(self.mode, self.batch)  # rows of the controller status
        self.stage = ControllerStage(self.scenario)
        self.adapt_isolated = self.stage.dm.adapt_isolated
        self.pub_cmd = self.output(topics.COMMAND, peers=['plant'], record=topics.COMMAND_RECORD)
        self.pub_ctl, self.ctl_packer = self.batch_output(topics.CONTROLLER_STATUS,
                                                          topics.CONTROLLER_STATUS_FIELDS)
        self.det_codec = self.codec(topics.DETECTOR_STATUS_FIELDS)
        self.cmd_codec = self.codec(topics.COMMAND_FIELDS)
        self.sub_det = self.sample_input(topics.DETECTOR_STATUS, self._on_detector,
                                         publishers=['detector'])
        self.lockstep = LockstepInputs()
        self.flag_ledger = SampleLedger(topics.DETECTOR_STATUS_RECORD.name)
        self.ahead_flags: dict = {}  # lockstep: k -> (flag, values) received ahead of the window
        self._promote_mark: int | None = None
        self.promoted = self.next_k = self.computed = 0
        self.latest_flag, self.latest_flag_k = False, -1
        self.create_service(Trigger, '~/reset_adaptation', self._reset_adaptation)
        if self.mode == 'lockstep':
            self.create_timer(0.05, self.inputs.wrap('ahead', self._promote_ahead),
                              clock=self.steady)

    # --- inputs ---------------------------------------------------------------------------
    def on_state(self, data: bytes) -> None:
        state = self.accept_state(data, self.next_k)
        if self.mode == 'realtime':
            self._compute(state, self.latest_flag)
            return
        self.lockstep.add_state(state)
        self._drain()

    def _on_detector(self, data):
        values = self.det_codec.decode(data)
        det = validate(topics.DETECTOR_STATUS_RECORD, values, self.T)
        k = int(det.sample)
        flag = adaptation_flag(det.i_m > 0.5, int(det.fault_class), self.adapt_isolated)
        if self.mode == 'lockstep':  # the status of sample k-1 or k (k = the next to compute)
            try:
                window(self.flag_ledger, k, values, self.next_k - 1, self.next_k)
            except InvalidRecord as exc:  # ahead: held, used only if nothing else comes
                if exc.kind == 'window' and k <= self.next_k + AHEAD_FLAGS:
                    self.ahead_flags.setdefault(k, (flag, values))
                raise
            self.ahead_flags.pop(k, None)
            self.flag_ledger.accept(k, values)
            self.lockstep.add_flag(k, flag)
            self._drain()
        else:
            window(self.flag_ledger, k, values, self.latest_flag_k + 1,
                   self.wall.latest(time.monotonic()))  # no re-anchoring on statuses
            self.flag_ledger.accept(k, values)
        if k > self.latest_flag_k:
            self.latest_flag, self.latest_flag_k = flag, k

    def _promote_ahead(self):
        """lockstep: the state of the next sample has waited a whole timer period (50-100 ms)
        for the detector status of the sample before, which arrived earlier, ahead of the
        window (the detector ran ahead on foreign states): use it rather than stall."""
        for j in [j for j in self.ahead_flags if j < self.next_k - 1]:
            del self.ahead_flags[j]
        j = self.next_k - 1
        if (j < 0 or self.next_k not in self.lockstep.states or j in self.lockstep.flags
                or j not in self.ahead_flags):
            self._promote_mark = None
            return
        if self._promote_mark != j:
            self._promote_mark = j
            return
        flag, values = self.ahead_flags.pop(j)
        self.promoted += 1
        self.get_logger().warning(f'used the detector status of sample {j} received ahead of '
                                  'its window (no other copy came)')
        self.flag_ledger.accept(j, values)
        self.lockstep.add_flag(j, flag)
        self._drain()

    def _drain(self):
        for state, flag_prev in self.lockstep.ready():
            self._compute(state, flag_prev)

    def _compute(self, state, flag_prev):
        command, status = self.stage.compute(state, flag_prev)
        self.pub_cmd.publish(self.cmd_codec.encode(*command))
        if self.record_log is not None:
            self.record_log.add(command)
        batch = self.ctl_packer.add(*status)
        if batch is not None:
            self.pub_ctl.publish(batch)
        self.computed += 1
        self.next_k = int(state.sample) + 1

    def _reset_adaptation(self, request, response):
        old = self.stage.reset_adaptation()
        response.success = True
        response.message = (f'theta_hat {old:.4g} -> 0 from sample {self.next_k} (the '
                            f'adaptation restarts)')
        self.get_logger().info(response.message)
        return response

    # --- health and end of run -------------------------------------------------------------
    def health_values(self) -> list:
        return [('computed', self.computed), ('next_sample', self.next_k),
                ('flags_used_from_ahead', self.promoted),
                ('theta_hat', f'{self.stage.theta_hat:.6g}'),
                ('non_finite_outputs', self.stage.non_finite)]

    def caught_up(self, last_sample: int) -> bool:
        return self.next_k > last_sample

    def end_of_run(self) -> None:
        self.get_logger().info(
            f'end of run: computed {self.computed} samples; rejected inputs: '
            f'{self.inputs.as_text() or "none"}; slow-path decodes: state '
            f'{self.state_codec.fallbacks}, detector status {self.det_codec.fallbacks}')

    def leaving(self) -> None:
        """Stopped by a signal (``host.host``, before the batches are flushed): the command
        publisher goes first, so the plant sees the controller leave the graph and takes the
        watchdog trip that follows for the clean stop it is, not a fault (issue 27, case 10)."""
        self.destroy_publisher(self.pub_cmd)


def main(args: list[str] | None = None) -> None:
    """Console script ``controller``."""
    raise SystemExit(run_node(ControllerNode, ControllerNode.NAME, args))


if __name__ == '__main__':
    main()
