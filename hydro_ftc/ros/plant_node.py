"""``/plant``: the simulated actuator (:class:`hydro_ftc.plant.Plant`) as a node.

Publishes per sample k: ``/clock`` (= t_k, before the state) and ``/hydro/state``
(:data:`~hydro_ftc.topics.STATE_FIELDS`); every ``batch`` samples ``/hydro/plant_truth``
(:data:`~hydro_ftc.topics.PLANT_TRUTH_FIELDS`, from :func:`hydro_ftc.simulator.plant_truth`,
one row per sample, batched layout; the rest at the end of the run);
subscribes ``/hydro/command``. Owns the fault: ``fault.ct``, ``fault.mu``, ``fault.t_f_s`` may
be set while running (``ros2 param set /plant fault.ct 4.5e-7``) and take effect from the next
integration step (:meth:`Plant.set_fault`); service ``~/clear_fault`` (std_srvs/Trigger) sets
``fault.ct = 0``.

lockstep: the loop of :func:`hydro_ftc.simulator.simulate`, split at the network: for sample k,
``plant.t_s = k T``, measurement, plant truth, publish clock/state/truth; on ``/hydro/command``
with ``sample == k``: ``plant.step(u_k, T)``, k += 1, publish the next sample. After the command
of sample n-1 it publishes a final ``/clock`` (n T) and ``/hydro/run_status`` ``done``.

realtime: a 1/T steady-clock timer; the due sample is ``floor((now - t0) / T)`` with t0 in
the timer's own phase (rcl timers skip missed ticks, so ticks are counted from the monotonic
clock, not assumed); the elapsed
periods are integrated with the last command held; state/command latency, missed ticks and late
commands go to ``/diagnostics``.
"""
from __future__ import annotations

import json
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from .. import topics
from ..params import FaultParams
from ..plant import Plant
from ..simulator import plant_truth
from . import qos
from .graph import StartupWait, missing_publishers, missing_subscribers, run_node, \
    steady_clock
from .messages import RUN_STATUS, BatchPacker, RawCodec, run_status_msg
from .params import ParameterGuard, current_values, declare, observer_names, \
    overrides_for_node, scenario_of

NAME = 'plant'


def latency_stats_ms(values):
    """``{median, p99, max}`` in ms of an array of seconds (None when empty).

    Percentiles interpolate linearly between order statistics (numpy's default method). Plain
    Python on purpose: the plant computes this every diagnostics period inside the 1 kHz loop,
    where ``np.median`` + ``np.percentile`` of a 250-sample window took 0.5-1 ms of the loop's
    thread (a sorted list: ~20 us).
    """
    n = len(values)
    if n == 0:
        return {'median': None, 'p99': None, 'max': None}
    xs = sorted(values.tolist() if hasattr(values, 'tolist') else values)

    def quantile(q):
        pos = q * (n - 1)
        lo = int(pos)
        hi = min(lo + 1, n - 1)
        return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)
    return {'median': quantile(0.5) * 1e3, 'p99': quantile(0.99) * 1e3, 'max': xs[-1] * 1e3}


class PlantNode(Node):
    """The plant node; ``stop`` completes with the exit code when the run is over."""

    def __init__(self, values):
        super().__init__(NAME, parameter_overrides=overrides_for_node(values))
        declare(self, NAME, values)
        values = current_values(self, NAME)
        self.scenario = scenario_of(values)
        self.mode = values['mode']
        self.observers = observer_names(values)
        self.T = self.scenario.sim.control_period_s
        self.n = self.scenario.n_samples
        self.plant = Plant(self.scenario.plant, self.scenario.fault)
        self.stop = Future()
        self.steady = steady_clock()

        self.pub_clock = self.create_publisher(ClockMsg, topics.CLOCK, qos.CLOCK)
        self.pub_state = self.create_publisher(Float64MultiArray, topics.STATE, qos.SAMPLE_PUB)
        self.pub_truth = self.create_publisher(Float64MultiArray, topics.PLANT_TRUTH,
                                               qos.SAMPLE_PUB)
        self.pub_status = self.create_publisher(String, RUN_STATUS, qos.LATCHED)
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS)
        self.sub_cmd = self.create_subscription(Float64MultiArray, topics.COMMAND,
                                                self._on_command, qos.SAMPLE_SUB, raw=True)
        self.create_service(Trigger, '~/clear_fault', self._clear_fault)
        self.guard = ParameterGuard(self, NAME, self._on_param_change)

        self.state_codec = RawCodec(topics.STATE_FIELDS)    # hot path: serialized bytes
        self.cmd_codec = RawCodec(topics.COMMAND_FIELDS)
        self.truth_packer = BatchPacker(topics.PLANT_TRUTH_FIELDS, values['batch'])
        self.clock_msg = ClockMsg()
        # run bookkeeping
        self.k = 0
        self.running = False
        self.finished = False
        self.u_held = 0.0
        self.last_cmd_k = -1
        self.stale_commands = 0
        self.ticks_missed = 0        # samples never published (timer ran late), realtime
        self.commands_late = 0       # command k not there when sample k+1 was due, realtime
        self.latency = np.empty(max(self.n, 1))
        self.tick_late = np.empty(max(self.n, 1))  # realtime: timer callback - due time, s
        self.n_ticks = 0
        self.miss_at = []            # realtime: (sample, periods skipped) of each skip
        self.n_latency = 0
        self.pub_time = np.zeros(max(self.n, 1))
        self.published = 0
        self.t_start = None
        self._diag_mark = (0, 0, 0, 0, time.monotonic())  # latency idx, missed, late, k, wall

        self.pub_status.publish(run_status_msg('waiting', sample=0, n_samples=self.n,
                                               t_s=0.0, mode=self.mode))
        self._startup = StartupWait(self, self._missing, self._start_run,
                                    lambda: self._finish('aborted', code=1),
                                    values['startup_timeout_s'])
        self._tick_timer = None
        # Warm-up: the first DiagnosticArray publish (and, formerly, np.percentile) cost ~10 ms
        # of first-call work; done during the run it stalled the realtime loop for 10 periods.
        self._publish_diagnostics()
        rate = values['diagnostics_rate_hz']
        self.create_timer(1.0 / rate, self._publish_diagnostics, clock=self.steady)
        self.create_timer(1.0, self._publish_progress, clock=self.steady)
        self.get_logger().info(f'{self.mode}: {self.n} samples of {self.T:g} s, waiting for '
                               f'controller, detector{"".join(", " + o for o in self.observers)}')

    # --- start-up handshake -------------------------------------------------------------
    def _missing(self):
        obs = self.observers
        return (missing_subscribers(self, self.pub_state, topics.STATE,
                                    ['controller', 'detector'] + obs)
                + missing_subscribers(self, self.pub_truth, topics.PLANT_TRUTH, obs)
                + missing_publishers(self, self.sub_cmd, topics.COMMAND, ['controller']))

    def _start_run(self):
        self.running = True
        self.t_start = time.monotonic()
        self.pub_status.publish(run_status_msg('running', sample=0, n_samples=self.n, t_s=0.0,
                                               mode=self.mode))
        self.get_logger().info('graph connected; run started')
        self._publish_sample(0)
        if self.mode == 'realtime':
            self._tick_timer = self.create_timer(self.T, self._tick, clock=self.steady)
            # Sample k is due at t0 + k T with t0 in the timer's own phase (its first call is
            # due at t0 + T). Taking t0 before creating the timer put every tick ~0.9 ms into
            # its period (publishing sample 0 took that long), so ordinary jitter pushed ticks
            # over the boundary and showed up as skipped periods every ~10 samples.
            self.t0 = (time.monotonic() + self._tick_timer.time_until_next_call() * 1e-9
                       - self.T)

    # --- one sample ---------------------------------------------------------------------
    def _publish_sample(self, k):
        plant = self.plant
        t = k * self.T
        plant.t_s = t  # exact sample time, as simulate() does
        y, v, a, p1, p2, xv = plant.measurement()
        _, _, ct, eta = plant_truth(plant)
        q_leak = plant.leak_flow_m3ps()
        ns = round(t * 1e9)
        stamp = self.clock_msg.clock
        stamp.sec, stamp.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        self.pub_clock.publish(self.clock_msg)
        self.pub_time[k] = time.monotonic()
        self.pub_state.publish(self.state_codec.encode(k, t, y, v, a, p1, p2, xv))
        truth = self.truth_packer.add(k, t, q_leak, q_leak * 60_000.0, ct, eta,
                                      plant.u_applied_v)
        if truth is not None:
            self.pub_truth.publish(truth)
        self.published += 1

    def _on_command(self, data):
        d = self.cmd_codec.decode(data)
        k = int(d[0])
        if not self.running or k > self.k or k < self.last_cmd_k:
            self.stale_commands += 1
            return
        if self.n_latency < len(self.latency):
            self.latency[self.n_latency] = time.monotonic() - self.pub_time[k]
            self.n_latency += 1
        if self.mode == 'realtime':
            self.u_held = d[2]
            self.last_cmd_k = k
            return
        if k != self.k:
            self.stale_commands += 1
            return
        self.last_cmd_k = k
        self.plant.step(d[2], self.T)
        self.k = k + 1
        if self.k >= self.n:
            self._finish('done')
        else:
            self._publish_sample(self.k)

    def _tick(self):
        if not self.running:
            return
        now = time.monotonic()
        due = min(int((now - self.t0) / self.T), self.n)
        if due <= self.k:
            return
        if self.n_ticks < len(self.tick_late):
            self.tick_late[self.n_ticks] = now - (self.t0 + due * self.T)
            self.n_ticks += 1
        if due - self.k > 1 and len(self.miss_at) < 10000:
            self.miss_at.append((self.k, due - self.k - 1))
        if self.last_cmd_k != self.k:
            self.commands_late += 1
        plant = self.plant
        for j in range(self.k, due):
            plant.t_s = j * self.T
            plant.step(self.u_held, self.T)
        self.ticks_missed += due - self.k - 1
        self.k = due
        if due >= self.n:
            self._finish('done')
        else:
            self._publish_sample(due)

    # --- parameters and services --------------------------------------------------------
    def _on_param_change(self, changed):
        if any(k.startswith('fault.') for k in changed):
            v = self.guard.values
            self.plant.set_fault(FaultParams(ct=v['fault.ct'], mu=v['fault.mu'],
                                             t_f_s=v['fault.t_f_s']))
            self.get_logger().info(f'fault set at sample {self.k}: {changed}')

    def _clear_fault(self, request, response):
        result = self.set_parameters([Parameter('fault.ct', value=0.0)])[0]
        response.success = result.successful
        response.message = (f'fault.ct = 0 from sample {self.k + 1}' if result.successful
                            else result.reason)
        return response

    # --- reporting ----------------------------------------------------------------------
    def summary(self):
        wall = (time.monotonic() - self.t_start) if self.t_start else 0.0
        sim = self.k * self.T
        lat = latency_stats_ms(self.latency[:self.n_latency])
        return {'mode': self.mode, 'samples': self.k, 'n_samples': self.n,
                'published': self.published, 'sim_s': sim, 'wall_s': wall,
                'steps_per_s': self.k / wall if wall > 0 else None,
                'rtf': sim / wall if wall > 0 else None,
                'ticks_missed': self.ticks_missed, 'commands_late': self.commands_late,
                'commands_received': self.n_latency, 'stale_commands': self.stale_commands,
                'ticks_on_time_pct': (100.0 * self.published / self.k) if self.k else None,
                'latency_ms': lat,
                'tick_late_ms': latency_stats_ms(self.tick_late[:self.n_ticks]),
                'skips': [list(m) for m in self.miss_at[:200]]}

    def _publish_progress(self):
        if self.running:
            self.pub_status.publish(run_status_msg('running', sample=self.k, n_samples=self.n,
                                                   t_s=self.k * self.T, mode=self.mode))

    def _publish_diagnostics(self):
        li, missed0, late0, k0, w0 = self._diag_mark
        now = time.monotonic()
        window = self.latency[li:self.n_latency]
        lat = latency_stats_ms(window)
        missed, late = self.ticks_missed - missed0, self.commands_late - late0
        rtf = (self.k - k0) * self.T / (now - w0) if now > w0 else 0.0
        self._diag_mark = (self.n_latency, self.ticks_missed, self.commands_late, self.k, now)
        st = DiagnosticStatus(name='hydro_ftc/plant', hardware_id='hydro_ftc')
        if not self.running:
            st.level, st.message = DiagnosticStatus.OK, ('finished' if self.finished
                                                         else 'waiting for the graph')
        elif missed or late:
            st.level = DiagnosticStatus.WARN
            st.message = f'{missed} ticks missed, {late} commands late in the last window'
        else:
            st.level, st.message = DiagnosticStatus.OK, 'on time'

        def f(x):
            return 'nan' if x is None else f'{x:.6g}'
        st.values = [KeyValue(key=k, value=str(v)) for k, v in (
            ('mode', self.mode), ('sample', self.k), ('t_s', f(self.k * self.T)),
            ('rtf', f(rtf)), ('ticks_missed_total', self.ticks_missed),
            ('commands_late_total', self.commands_late),
            ('latency_ms_median', f(lat['median'])), ('latency_ms_p99', f(lat['p99'])),
            ('latency_ms_max', f(lat['max'])), ('fault_ct', f(self.plant.fault.ct)))]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)

    def _finish(self, state, code=0):
        if self.finished:
            return
        self.finished = True
        self.running = False
        if self._tick_timer is not None:
            self._tick_timer.cancel()
        truth = self.truth_packer.flush()
        if truth is not None:
            self.pub_truth.publish(truth)
        ns = round(self.k * self.T * 1e9)
        self.clock_msg.clock.sec, self.clock_msg.clock.nanosec = divmod(ns, 1_000_000_000)
        self.pub_clock.publish(self.clock_msg)
        summary = self.summary()
        self.pub_status.publish(run_status_msg(state, sample=self.k, n_samples=self.n,
                                               last_sample=self.k - 1, t_s=self.k * self.T,
                                               summary=summary, mode=self.mode))
        self._publish_diagnostics()
        self.get_logger().info('run ' + state + ': ' + json.dumps(summary))
        print('HYDRO_FTC_SUMMARY ' + json.dumps(summary), flush=True)
        for pub in (self.pub_status, self.pub_state, self.pub_truth):
            pub.wait_for_all_acked(Duration(seconds=2.0))
        self.stop.set_result(code)


def main(args=None):
    """Console script ``plant``."""
    raise SystemExit(run_node(PlantNode, NAME, args))


if __name__ == '__main__':
    main()
