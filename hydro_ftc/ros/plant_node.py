"""``/plant``: the plant stage (:class:`hydro_ftc.core.engine.PlantStage`) as the leader loop
node (:class:`~hydro_ftc.ros.loop_node.LoopNode`): it draws the run id, announces the run on
``/hydro/run_status`` and ends it.

Per sample k: ``/hydro/state`` first (the critical path), ``/clock`` every ``batch`` samples
(and a final one, n T), a ``/hydro/plant_truth`` row (batched: lockstep 100 a message,
:func:`~hydro_ftc.ros.record_log.batch_rows`); ``/hydro/plant_failsafe``
(latched) on every watchdog trip and release. lockstep: the valid command of sample k (run
token, :func:`hydro_ftc.core.engine.validate`, the sample in progress; anything else is
rejected and counted, never integrated) is held over one period, then sample k+1 (paced to
``max_rtf`` if set); none within ``lockstep_timeout_s``: the run is aborted (exit 1).
realtime: a 1/T steady-clock timer; the due sample is ``floor((now - t0) / T)`` and every
elapsed period is integrated with the last command held (``held_command_sample`` says which);
the command watchdog (:class:`hydro_ftc.core.engine.CommandWatchdog`) holds the fail-safe after
``command_timeout_s`` without a valid command. Owns the fault: ``fault.*`` live (from the next
integration step, :meth:`PlantStage.set_fault <hydro_ftc.core.engine.PlantStage.set_fault>`),
``~/clear_fault``. The protocol: docs/architecture.md ("The node graph").
"""
from __future__ import annotations

import json
import time
from typing import Any

from rclpy.parameter import Parameter
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from ..bag.cdr import encode_clock
from ..core import topics
from ..core.engine import FAULT_CLASS_FIELDS, CommandWatchdog, FailSafe, InvalidRecord, \
    PlantStage, validate
from ..core.plant_counters import PlantCounters
from ..core.traffic import SampleLedger, window
from . import qos
from .diagnostics import Status, Updater
from .host import run_node
from .loop_node import LoopNode
from .messages import run_status_msg
from .record_log import batch_rows

class PlantNode(LoopNode):
    """The plant, the leader of the loop (:class:`LoopNode`): it announces the run, publishes
    state k and integrates command k."""

    NAME = 'plant'
    LEADER = True
    # its input and, as the run's authority, the latched topics any reader of the run
    # (controller, detector, the launcher, analyze) takes for the run's (issue 27)
    EXPECTED_PUBLISHERS = {t: topics.GRAPH_PUBLISHERS[t] for t in (
        topics.COMMAND, *topics.LATCHED_READ_TOPICS)}

    def configure(self, values: dict) -> None:
        """The stage, the command watchdog, the outputs, the command input, ~/clear_fault,
        the run's bookkeeping and the steady-clock timers."""
        # /clock every `batch` samples: the recorder dates the messages that carry no time
        # (fault flag, ...) by it; the truth rows by the rule of the recorder's batches
        self.clock_every, self.batch = self.batch, batch_rows(self.mode, self.batch)
        self.continuous = values['continuous']
        self.n = None if self.continuous else self.scenario.n_samples
        self.stage = PlantStage(self.scenario)
        self.watchdog = CommandWatchdog(max(1, round(values['command_timeout_s'] / self.T)),
                                        FailSafe(values['failsafe'],
                                                 values['failsafe_hold_gain_vpm'],
                                                 values['failsafe_hold_damping_vspm']))
        self.failsafe_shutdown: str | None = None  # the fail-safe holds for a clean stop
        self.lockstep_timeout_s = values['lockstep_timeout_s']
        self.max_rtf = values['max_rtf']
        self._create_outputs()
        self.sub_cmd = self.sample_input(topics.COMMAND, self._on_command,
                                         publishers=['controller'])
        self.cmd_ledger = SampleLedger(topics.COMMAND_RECORD.name)
        self.command_before_start: int | None = None
        self.create_service(Trigger, '~/clear_fault', self._clear_fault)
        self._reset_bookkeeping()
        self._create_timers(values)

    def _create_outputs(self) -> None:
        """/clock, state (lockstep: its log first), truth, run status, fail-safe flag, the
        hot-path codecs and the /diagnostics updater."""
        self.pub_clock = self.create_publisher(ClockMsg, topics.CLOCK, qos.CLOCK)
        self.pub_state = self.output(topics.STATE, peers=['controller', 'detector'],
                                     record=topics.STATE_RECORD)
        self.pub_truth, self.truth_packer = self.batch_output(topics.PLANT_TRUTH,
                                                              topics.PLANT_TRUTH_FIELDS)
        self.pub_status = self.create_publisher(String, topics.RUN_STATUS, qos.LATCHED)
        self.pub_failsafe = self.create_publisher(Bool, topics.PLANT_FAILSAFE, qos.LATCHED)
        self.state_codec = self.codec(topics.STATE_FIELDS)
        self.cmd_codec = self.codec(topics.COMMAND_FIELDS)
        self.diag = Updater(self)
        self.diag.add('hydro_ftc/plant', self._diagnose)

    def _reset_bookkeeping(self) -> None:
        """The run's counters, rings and marks."""
        self.next_clock_k = 0
        self.k = 0
        self.running = False
        self.finished = False
        self.u_held = 0.0
        self.last_cmd_k = -1
        self.counts = PlantCounters(time.monotonic())  # timing, misses, the summary's figures
        self.last_progress = time.monotonic()
        self.pending_publish = False  # lockstep with max_rtf: the next sample waits its time

    def _create_timers(self, values: dict) -> None:
        """The diagnostics warm-up and the steady-clock timers."""
        self._tick_timer: Timer | None = None
        self._pace_timer: Timer | None = None
        self.diag.update()  # warm-up: the first publish costs ~10 ms (docs/notes.md)
        rate = values['diagnostics_rate_hz']
        self.create_timer(1.0 / rate, self.inputs.wrap('diagnostics', self.diag.update),
                          clock=self.steady)  # also forced on watchdog changes and the end
        self.create_timer(1.0, self.inputs.wrap('progress', self._publish_progress),
                          clock=self.steady)
        if self.mode == 'lockstep':
            self.create_timer(0.25, self.inputs.wrap('watchdog', self._check_stall),
                              clock=self.steady)
        length = 'until stopped' if self.continuous else f'{self.n} samples'
        self.get_logger().info(f'{self.mode}: {length} of {self.T:g} s, waiting for '
                               f'controller, detector{"".join(", " + o for o in self.observers)}')

    # --- start-up handshake -------------------------------------------------------------
    def on_unique(self) -> None:
        """The first publications, once no other /plant is on the domain: a plant that refuses
        to start publishes nothing (its 'aborted' used to end the graph already running)."""
        self.pub_status.publish(self._status('waiting', sample=0, t_s=0.0))
        self.pub_failsafe.publish(Bool(data=False))
        self.run_config.publish()

    def busy(self) -> str | None:
        if self.command_before_start is None:
            return None
        return (f'commands (sample {self.command_before_start}) arrive before this plant '
                'started: another plant is running')

    def _status(self, state: str, **fields: Any) -> String:
        return run_status_msg(state, run_id=self.run_id, n_samples=self.n, mode=self.mode,
                              **fields)

    def on_startup_timeout(self) -> None:
        self._finish('aborted', code=1)

    def on_connected(self) -> None:
        self.running = True
        self.last_progress = time.monotonic()
        self.counts.start(self.last_progress)
        self.pub_status.publish(self._status('running', sample=0, t_s=0.0))
        self.get_logger().info('graph connected; run started')
        self._publish_sample(0)
        if self.mode == 'realtime':
            self._tick_timer = self.create_timer(self.T, self.inputs.wrap('tick', self._tick),
                                                 clock=self.steady)
            # sample k is due at t0 + k T, t0 in the timer's own phase (docs/notes.md §4)
            self.t0 = (time.monotonic() + self._tick_timer.time_until_next_call() * 1e-9
                       - self.T)
        elif self.max_rtf > 0.0:
            self._pace_timer = self.create_timer(self.T / self.max_rtf,
                                                 self.inputs.wrap('pace', self._pace),
                                                 clock=self.steady)

    def _at_end(self, k: int) -> bool:
        return self.n is not None and k >= self.n

    # --- one sample ---------------------------------------------------------------------
    def _publish_sample(self, k: int) -> None:
        state, truth = self.stage.sample(k)
        self.counts.published_at(k, time.monotonic())
        # the state first: it is the critical path (controller); everything else after it
        self.pub_state.publish(self.state_codec.encode(*state))
        if self.record_log is not None:
            self.record_log.add(state)
        if k >= self.next_clock_k:  # (realtime may skip the multiple of clock_every)
            self._publish_clock(k)
            self.next_clock_k = (k // self.clock_every + 1) * self.clock_every
        batch = self.truth_packer.add(*truth)
        if batch is not None:
            self.pub_truth.publish(batch)

    def _publish_clock(self, k: int) -> None:
        """``/clock`` = t_k (raw CDR bytes), every ``clock_every`` samples and at the end."""
        sec, nanosec = divmod(round(k * self.T * 1e9), 1_000_000_000)
        self.pub_clock.publish(encode_clock(sec, nanosec))

    def _on_command(self, data: bytes) -> None:
        # a command of another run (a bag played back, a leftover tool) is a stray, 'foreign',
        # not proof of a second plant (issue 27, case 8): another /plant is found by its name
        values = self.cmd_codec.decode(data)
        cmd = validate(topics.COMMAND_RECORD, values, self.T)
        k = int(cmd.sample)
        if self.finished:
            return  # after the end (realtime: the command of the last state) - not an input
        if not self.running:
            self.command_before_start = k  # a controller serving another plant (_busy)
            raise InvalidRecord('not_running', f'command for sample {k} outside a run')
        try:  # the first copy of a sample after the last command, up to the one in progress
            window(self.cmd_ledger, k, values, self.last_cmd_k + 1, self.k)
        except InvalidRecord:
            self.counts.stale_commands += 1
            raise
        self.cmd_ledger.accept(k, values)
        self.last_progress = time.monotonic()
        self.counts.command(k, self.last_progress)
        self.last_cmd_k = k
        released = self.watchdog.answered()
        if self.mode == 'realtime':
            self.u_held = cmd.u_v
            if released:
                self._announce_failsafe(False)
            return
        if k != self.k:
            self.counts.stale_commands += 1
            return
        self.stage.apply(cmd.u_v, command_sample=k)
        self.k = k + 1
        if self._at_end(self.k):
            self._finish('done')
        elif self._pace_timer is not None:
            self.pending_publish = True
        else:
            self._publish_sample(self.k)

    def _pace(self) -> None:
        if self.pending_publish and self.running:
            self.pending_publish = False
            self._publish_sample(self.k)

    def _check_stall(self) -> None:
        if not self.running or self.finished:
            return
        waited = time.monotonic() - self.last_progress
        if waited > self.lockstep_timeout_s:
            self.get_logger().error(
                f'lockstep stalled: no valid command for sample {self.k} from /controller in '
                f'{waited:.1f} s (lockstep_timeout_s = {self.lockstep_timeout_s:g}); rejected '
                f'inputs: {self.inputs.as_text() or "none"}; aborting the run')
            self._finish('aborted', code=1)

    def shutdown_reason(self) -> str | None:
        """Why a watchdog trip now is a clean stop, not a fault (issue 27, case 10): this plant
        was sent a stop signal (``stop_signals``, set by ``host.host``), or the graph's
        controller has left - it destroys its command publisher first when it is stopped
        (``ControllerNode.leaving``); None while neither (a stall: the controller is there and
        silent)."""
        if getattr(self, 'stop_signals', None):
            return 'this plant is stopping'
        if not any(i.node_name == 'controller'
                   for i in self.get_publishers_info_by_topic(topics.COMMAND)):
            return 'the controller has stopped'
        return None

    def _announce_failsafe(self, active: bool) -> None:
        wd = self.watchdog
        self.failsafe_shutdown = self.shutdown_reason() if active else None
        if active and self.failsafe_shutdown:
            self.get_logger().warning(
                f'command watchdog: no command for {wd.unanswered} control periods at sample '
                f'{self.k} during a shutdown ({self.failsafe_shutdown}); holding the fail-safe '
                f'command ({wd.failsafe.mode})')
        elif active:
            self.get_logger().error(
                f'command watchdog: no valid command for {wd.unanswered} control periods '
                f'(command_timeout_s = {wd.timeout_samples * self.T:g} s) at sample '
                f'{self.k}; holding the fail-safe command ({wd.failsafe.mode})')
        else:
            self.get_logger().warning(f'command watchdog: commands resumed at sample {self.k}; '
                                      'fail-safe released')
        self.pub_failsafe.publish(Bool(data=active))
        self.diag.update()

    def _tick(self) -> None:
        if not self.running:
            return
        now = time.monotonic()
        due = int((now - self.t0) / self.T)
        if self.n is not None:
            due = min(due, self.n)
        if due <= self.k:
            return
        self.counts.tick(self.k, due, now - (self.t0 + due * self.T), self.last_cmd_k == self.k)
        if self.watchdog.advance(self.stage, due, self.u_held, self.last_cmd_k):
            self._announce_failsafe(True)
        self.k = due
        if self._at_end(due):
            self._finish('done')
        else:
            self._publish_sample(due)

    # --- parameters and services --------------------------------------------------------
    def on_parameters(self, changed: dict) -> None:
        if any(k.startswith('fault.') for k in changed):
            classes = {name: changed.get(f'fault.{name}') for name in FAULT_CLASS_FIELDS}
            fault = self.stage.set_fault(ct=changed.get('fault.ct'), mu=changed.get('fault.mu'),
                                         t_f_s=changed.get('fault.t_f_s'), **classes)
            self.guard.log(  # written outside the set: a log call costs ~0.4 ms
                f'fault set after sample {self.k}: C_t = {fault.ct:g}, mu = {fault.mu:g}, '
                f'onset T_f = {fault.t_f_s:g} s (changed: {changed})')

    def _clear_fault(self, request: Any, response: Any) -> Any:
        result = self.set_parameters([Parameter('fault.ct', value=0.0)])[0]
        response.success = result.successful
        response.message = (f'fault.ct = 0 from sample {self.k + 1}' if result.successful
                            else result.reason)
        return response

    # --- reporting ----------------------------------------------------------------------
    def summary(self) -> dict:
        return {'mode': self.mode, 'run_id': self.run_id, 'n_samples': self.n,
                **self.counts.summary(self.k, self.T, time.monotonic()),
                **self.traffic_summary(),
                'failsafe_trips': self.watchdog.trips,
                'failsafe_trips_plant_late': self.watchdog.stall_trips,
                'failsafe_samples': self.watchdog.samples}

    def _publish_progress(self) -> None:
        if self.running:
            self.pub_status.publish(self._status('running', sample=self.k,
                                                 t_s=self.k * self.T))

    def _diagnose(self, st: Status) -> None:
        win = self.counts.window(self.k, self.T, time.monotonic())
        lat = win.latency_ms
        if not self.running:
            st.summary(Status.OK, 'finished' if self.finished else 'waiting for the graph')
        elif self.watchdog.active and self.failsafe_shutdown:
            st.summary(Status.WARN, f'command watchdog: fail-safe ({self.watchdog.failsafe.mode}) '
                       f'during a shutdown ({self.failsafe_shutdown})')
        elif self.watchdog.active:
            st.summary(Status.ERROR, f'command watchdog: fail-safe ({self.watchdog.failsafe.mode}) '
                       f'since {self.watchdog.unanswered} control periods without a valid command')
        elif win.ticks_missed or win.commands_late:
            st.summary(Status.WARN, f'{win.ticks_missed} ticks missed, {win.commands_late} '
                       'commands late in the last window')
        elif self.traffic.strays:
            st.summary(Status.WARN, f'publishers not of this graph: {self.traffic.as_text()}')
        else:
            st.summary(Status.OK, 'on time')

        def f(x: float | None) -> str:
            return 'nan' if x is None else f'{x:.6g}'
        fault = self.stage.fault
        for key, value in (
            ('mode', self.mode), ('sample', self.k), ('t_s', f(self.k * self.T)),
            ('rtf', f(win.rtf)), ('ticks_missed_total', self.counts.ticks_missed),
            ('commands_late_total', self.counts.commands_late),
            ('latency_ms_median', f(lat['median'])), ('latency_ms_p99', f(lat['p99'])),
            ('latency_ms_max', f(lat['max'])), ('fault_ct', f(fault.ct)),
            ('fault_t_f_s', f(fault.t_f_s)), ('failsafe', int(self.watchdog.active)),
            ('failsafe_trips', self.watchdog.trips),
            ('failsafe_trips_plant_late', self.watchdog.stall_trips), *self.input_values()):
            st.add(key, value)

    def _finish(self, state: str, code: int = 0) -> None:
        if self.finished:
            return
        self.finished = True
        self.running = False
        for timer in (self._tick_timer, self._pace_timer):
            if timer is not None:
                timer.cancel()
        self.flush_batches()
        self._publish_clock(self.k)
        summary = self.summary()
        self.pub_status.publish(self._status(state, sample=self.k, last_sample=self.k - 1,
                                             t_s=self.k * self.T, summary=summary))
        self.diag.update()
        self.get_logger().info('run ' + state + ': ' + json.dumps(summary))
        print('HYDRO_FTC_SUMMARY ' + json.dumps(summary), flush=True)
        self.await_acks(self.pub_status)
        self.stop.set_result(code)


def main(args: list[str] | None = None) -> None:
    """Console script ``plant``."""
    raise SystemExit(run_node(PlantNode, PlantNode.NAME, args))


if __name__ == '__main__':
    main()
