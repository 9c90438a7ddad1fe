"""``monitor`` / ``hydro-ftc monitor``: live terminal view of a running hydro_ftc graph.

Run: ``hydro-ftc monitor [--plain] [--rate HZ] [--use-sim-time] [--domain-id N]
[--ros-args ...]``.

Subscribes ``/hydro/detector_status`` and ``/hydro/controller_status`` (BEST_EFFORT, depth
10: an observer must never hold back the loop's reliable writers, and only the latest sample
is shown; controller_status comes in batches, of which the last row is shown),
``/hydro/fault_flag`` (transient local, so the current I_m is known at once) and
``/diagnostics``. Shows the sample k and its time, I_m, V3, Vr and the margin V3/Vr (with the
bare-test violation), theta_hat and the estimated leak flow in L/min, the time of every I_m
transition (sample time and node clock), message rates, and every diagnostic status, with
the deadline-miss / skipped-tick counters of the plant highlighted.

Output: an ANSI screen redrawn ``--rate`` times a second (default 4) on a terminal; with
``--plain``, or when stdout is not a tty, one line per second. Ctrl-C or SIGTERM exit with
code 0. ``--use-sim-time`` sets the node's ``use_sim_time`` (times then follow /clock).

Discovery stays on localhost; the domain is ``--domain-id``, else ``ROS_DOMAIN_ID``, else 0 (the
monitor must join the graph it watches; see :mod:`hydro_ftc.graph_env`).
"""
from __future__ import annotations

import argparse
import collections
import os
import signal
import sys
import time

from hydro_ftc.core.topics import (CONTROLLER_STATUS, CONTROLLER_STATUS_FIELDS, DETECTOR_STATUS,
                              DETECTOR_STATUS_FIELDS, DIAGNOSTICS, FAULT_FLAG)

NODE_NAME = 'hydro_monitor'
CLEAR = '\x1b[H\x1b[2J'
BOLD, RED, GREEN, YELLOW, RESET = '\x1b[1m', '\x1b[31m', '\x1b[32m', '\x1b[33m', '\x1b[0m'
LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}
DEADLINE_WORDS = ('deadline', 'miss', 'skip', 'overrun', 'late', 'latency')
"""Diagnostic keys shown as timing (the plant's ticks_missed_total, commands_late_total,
latency_ms_*)."""
MAX_TRANSITIONS = 8


class MonitorState:
    """What the monitor knows; pure Python (filled by the node, rendered by :func:`render`)."""

    def __init__(self):
        self.detector = None      # {field: value}
        self.controller = None
        self.flag = None          # latest /hydro/fault_flag
        self.transitions = []     # [(sample t_s or None, clock s, value)]
        self.diagnostics = {}     # name -> (level, message, {key: value}, hardware_id)
        self.counts = collections.Counter()
        self._rate_window = collections.deque()  # (wall time, counts snapshot)

    def on_detector(self, values):
        """A detector_status sample (dict of DETECTOR_STATUS_FIELDS)."""
        self.detector = values
        self.counts[DETECTOR_STATUS] += 1

    def on_controller(self, values):
        """A controller_status sample (dict of CONTROLLER_STATUS_FIELDS)."""
        self.controller = values
        self.counts[CONTROLLER_STATUS] += 1

    def on_flag(self, value, clock_s):
        """A fault_flag message; records a transition when the value changes."""
        value = bool(value)
        self.counts[FAULT_FLAG] += 1
        if value != self.flag:
            t = self.detector.get('t_s') if self.detector else None
            self.transitions.append((t, clock_s, value))
        self.flag = value

    def on_diagnostics(self, statuses):
        """A DiagnosticArray's statuses as (name, level, message, hardware_id, {key: value})."""
        self.counts[DIAGNOSTICS] += 1
        for name, level, message, hw, values in statuses:
            self.diagnostics[name] = (level, message, values, hw)

    def rates(self, now, window_s=2.0):
        """Messages per second per topic over the last ``window_s``."""
        self._rate_window.append((now, dict(self.counts)))
        while len(self._rate_window) > 1 and now - self._rate_window[0][0] > window_s:
            self._rate_window.popleft()
        t0, c0 = self._rate_window[0]
        dt = now - t0
        if dt <= 0.0:
            return {}
        return {k: (v - c0.get(k, 0)) / dt for k, v in self.counts.items()}

    def deadline_items(self):
        """[(status name, key, value)] of diagnostic values about deadlines / skipped ticks."""
        out = []
        for name, (_, _, values, _) in sorted(self.diagnostics.items()):
            for key, value in values.items():
                if any(w in key.lower() for w in DEADLINE_WORDS):
                    out.append((name, key, value))
        return out


def _num(v, fmt='.4g'):
    return '-' if v is None else format(v, fmt)


def render(state, clock_s, rates=None, color=True):
    """The screen (list of lines) for the current state."""
    def c(code, text):
        return f'{code}{text}{RESET}' if color else text

    det, ctl = state.detector or {}, state.controller or {}
    i_m = state.flag if state.flag is not None else (
        bool(det.get('i_m', 0.0) > 0.5) if det else None)
    flag = '-' if i_m is None else (c(RED + BOLD, 'I_m = 1  FAULT') if i_m
                                    else c(GREEN, 'I_m = 0  ok'))
    v3, vr = det.get('v3'), det.get('vr')
    ratio = v3 / vr if (v3 is not None and vr) else None
    raw = det.get('raw_violation')
    lines = [c(BOLD, 'hydro_ftc monitor') + f'   clock {clock_s:.3f} s   sample '
             f'{_num(det.get("sample"), ".0f")}   t = {_num(det.get("t_s"), ".3f")} s',
             f'  {flag}',
             f'  V3 {_num(v3, ".4g")}   Vr {_num(vr, ".4g")}   V3/Vr {_num(ratio, ".3g")}'
             + (c(YELLOW, '   V3 > Vr') if raw and raw > 0.5 else ''),
             f'  theta_hat {_num(ctl.get("theta_hat"), ".4g")} m^3/(s sqrt(Pa))   '
             f'leak est {_num(ctl.get("leak_lpm_est"), ".3f")} L/min   '
             f'z1 {_num(None if ctl.get("z1_m") is None else ctl["z1_m"] * 1e3, ".3f")} mm   '
             f'FTC active {_num(ctl.get("ftc_active"), ".0f")}']
    lines.append('  flag transitions:' + ('' if state.transitions else ' none'))
    for t, clk, value in state.transitions[-MAX_TRANSITIONS:]:
        lines.append(f'    t = {_num(t, ".4f")} s (clock {clk:.3f} s) -> I_m = {int(value)}')
    items = state.deadline_items()
    lines.append('  deadline misses / latency:' + ('' if items else ' (no diagnostics yet)'))
    for name, key, value in items:
        lines.append(f'    {name}: {key} = {value}')
    if state.diagnostics:
        lines.append('  diagnostics:')
        for name, (level, message, _, _) in sorted(state.diagnostics.items()):
            text = f'{LEVELS.get(level, level)}'
            code = GREEN if level == 0 else (YELLOW if level == 1 else RED)
            lines.append(f'    [{c(code, text)}] {name}: {message}')
    if rates:
        lines.append('  rates: ' + ', '.join(f'{k} {v:.0f}/s' for k, v in sorted(rates.items())))
    return lines


def plain_line(state, clock_s):
    """The one-line summary of ``--plain`` mode."""
    det, ctl = state.detector or {}, state.controller or {}
    i_m = state.flag if state.flag is not None else (
        int(det['i_m'] > 0.5) if det else None)
    v3, vr = det.get('v3'), det.get('vr')
    ratio = v3 / vr if (v3 is not None and vr) else None
    misses = ' '.join(f'{k}={v}' for _, k, v in state.deadline_items())
    last = state.transitions[-1] if state.transitions else None
    trans = f' last_transition t={_num(last[0], ".4f")}->{int(last[2])}' if last else ''
    return (f'clock={clock_s:.3f} k={_num(det.get("sample"), ".0f")} '
            f't={_num(det.get("t_s"), ".3f")} I_m={"-" if i_m is None else int(i_m)} '
            f'V3={_num(v3)} Vr={_num(vr)} V3/Vr={_num(ratio, ".3g")} '
            f'theta_hat={_num(ctl.get("theta_hat"))} '
            f'leak_est_lpm={_num(ctl.get("leak_lpm_est"), ".3f")}'
            f'{trans}' + (f' {misses}' if misses else ''))


def _parser():
    ap = argparse.ArgumentParser(prog='hydro-ftc monitor',
                                 description='live terminal view of a running hydro_ftc graph')
    ap.add_argument('--plain', action='store_true',
                    help='one line per second (default when stdout is not a terminal)')
    ap.add_argument('--rate', type=float, default=4.0, help='screen redraws per second')
    ap.add_argument('--use-sim-time', action='store_true', help='use /clock for node time')
    ap.add_argument('--domain-id', type=int, default=None, help='ROS_DOMAIN_ID to join')
    return ap


def make_node(state, args, out):
    """The monitor node (imports rclpy)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Bool, Float64MultiArray

    from hydro_ftc.ros.qos import DIAGNOSTICS as DIAG_QOS
    from hydro_ftc.ros.qos import LATCHED
    from hydro_ftc.ros.messages import LayoutError, unpack

    light = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.BEST_EFFORT)

    class MonitorNode(Node):
        """Subscriptions fill ``state``; a timer redraws."""

        def __init__(self):
            overrides = [Parameter('use_sim_time', Parameter.Type.BOOL, True)] \
                if args.use_sim_time else []
            super().__init__(NODE_NAME, parameter_overrides=overrides)
            self.plain = args.plain or not out.isatty()
            self.create_subscription(Float64MultiArray, DETECTOR_STATUS,
                                     self._array(state.on_detector, DETECTOR_STATUS_FIELDS),
                                     light)
            self.create_subscription(Float64MultiArray, CONTROLLER_STATUS,
                                     self._array(state.on_controller, CONTROLLER_STATUS_FIELDS),
                                     light)
            self.create_subscription(Bool, FAULT_FLAG,
                                     lambda m: state.on_flag(m.data, self._clock_s()), LATCHED)
            self.create_subscription(DiagnosticArray, DIAGNOSTICS, self._diag, DIAG_QOS)
            period = 1.0 if self.plain else 1.0 / max(0.2, min(args.rate, 50.0))
            # redraw on the steady clock: with use_sim_time and no /clock yet a ROS-time timer
            # would never fire
            self.create_timer(period, self.redraw, clock=Clock(clock_type=ClockType.STEADY_TIME))

        @staticmethod
        def _array(callback, fields):
            def cb(msg):  # 1-row or batched (controller_status): the latest row is shown
                try:
                    values = unpack(msg)
                except LayoutError:
                    values = unpack(msg, fields) if not msg.layout.dim else None
                if values is not None:
                    callback(values)
            return cb

        def _diag(self, msg):
            state.on_diagnostics([(s.name, int.from_bytes(s.level, 'little')
                                   if isinstance(s.level, bytes) else int(s.level),
                                   s.message, s.hardware_id,
                                   {kv.key: kv.value for kv in s.values})
                                  for s in msg.status])

        def _clock_s(self):
            return self.get_clock().now().nanoseconds * 1e-9

        def redraw(self):
            now = self._clock_s()
            if self.plain:
                out.write(plain_line(state, now) + '\n')
            else:
                lines = render(state, now, state.rates(time.monotonic()))
                out.write(CLEAR + '\n'.join(lines) + '\n')
            out.flush()

    return MonitorNode()


def main(argv=None):
    """Run the monitor until Ctrl-C / SIGTERM; returns 0."""
    import rclpy
    from rclpy.utilities import remove_ros_args

    from hydro_ftc.graph_env import apply_to_current_process
    from hydro_ftc.ros.spin import spin

    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(remove_ros_args(['monitor'] + argv)[1:])
    if args.domain_id is not None:
        os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
    apply_to_current_process(domain_id=0)
    # A background job of a non-interactive shell starts with SIGINT ignored; the monitor is
    # an interactive tool: Ctrl-C / kill -INT must stop it (rclpy chains to this handler).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    rclpy.init(args=['monitor'] + argv)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    state = MonitorState()
    node = None
    try:
        node = make_node(state, args, sys.stdout)
        spin(node)
    except KeyboardInterrupt:
        pass
    except Exception as exc:  # noqa: BLE001 - ExternalShutdownException after SIGTERM etc.
        if rclpy.ok():
            raise
        del exc
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if not (args.plain or not sys.stdout.isatty()):
        sys.stdout.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
