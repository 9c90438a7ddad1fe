"""``monitor`` / ``hydro-ftc monitor``: live terminal view of a running hydro_ftc graph.

Run: ``hydro-ftc monitor [--plain] [--rate HZ] [--use-sim-time] [--domain-id N]
[--ros-args ...]``.

Subscribes ``/hydro/detector_status`` and ``/hydro/controller_status`` (BEST_EFFORT, depth
10: an observer must never hold back the loop's reliable writers, and only the latest sample
is shown; controller_status comes in batches, of which the last row is shown),
``/hydro/fault_flag`` (transient local, so the current I_m is known at once) and
``/diagnostics``. Shows the sample k and its simulated time t_k (from the data, never the
wall clock), I_m, V3, Vr and the margin V3/Vr (with the bare-test violation), theta_hat and
the estimated leak flow in L/min, every I_m transition dated by the data (sample and t_s: a
change of ``i_m`` between two detector_status samples, or the detector's
``last_transition_t_s`` on /diagnostics - so a monitor opened after the fault still shows
when it was detected), message rates, and every diagnostic status, with the deadline-miss /
skipped-tick counters of the plant highlighted. When nothing arrives for
:data:`SILENCE_S` it says so, with the domain it listens on and how to pick another.

Output: an ANSI screen redrawn ``--rate`` times a second (default 4) on a terminal; with
``--plain``, or when stdout is not a tty, one line per second. Ctrl-C or SIGTERM exit with
code 0. ``--use-sim-time`` sets the node's ``use_sim_time`` (times then follow /clock).

Discovery stays on localhost. The domain is ``--domain-id``, else ``--run DIR`` (the
``domain_id`` of ``DIR/run.json``), else ``ROS_DOMAIN_ID``, else the domain of the one
``hydro-ftc run`` now holding a domain lease on this machine (:func:`find_run_domains`: the
lock files of :func:`hydro_ftc.graph_env.allocate_domain`; with several, the newest, and the
others are listed), else 0 (a hand-started graph). The choice is printed.
"""
from __future__ import annotations

import argparse
import collections
import os
import sys
import time
from typing import Any, Callable, Mapping, Sequence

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
SILENCE_S = 3.0
"""Seconds without any message after which the monitor says that nothing arrives."""


class MonitorState:
    """What the monitor knows; pure Python (filled by the node, rendered by :func:`render`).

    ``transitions`` is a list of ``(sample or None, t_s, value, source)`` dated by the data:
    source ``'data'`` when two consecutive detector_status samples (k-1, k) differ (sample k is
    the change), ``'data, after a gap'`` when samples in between were not received (the change
    lies in (k_prev, k]), ``'detector'`` when the detector's /diagnostics reported it
    (``last_transition_t_s``: exact, also for a change before the monitor joined)."""

    def __init__(self, period_s: float | None = None) -> None:
        self.detector: Mapping[str, float] | None = None      # {field: value}
        self.controller: Mapping[str, float] | None = None
        self.flag: bool | None = None          # latest /hydro/fault_flag
        self.transitions = []     # [(sample or None, t_s, value, source)]
        self.diagnostics = {}     # name -> (level, message, {key: value}, hardware_id)
        self.counts = collections.Counter()
        self.period_s = period_s  # control period (from the samples if None)
        self.joined_with: bool | None = None   # I_m of the first detector sample seen
        self.last_rx: float | None = None  # steady time of the last message (set by the node)
        self._rate_window = collections.deque()  # (wall time, counts snapshot)

    def on_detector(self, values: Mapping[str, float]) -> None:
        """A detector_status sample (dict of DETECTOR_STATUS_FIELDS)."""
        prev = self.detector
        self.detector = values
        self.counts[DETECTOR_STATUS] += 1
        value = bool(values.get('i_m', 0.0) > 0.5)
        if prev is None:
            self.joined_with = value
            return
        if self.period_s is None and values.get('sample') != prev.get('sample'):
            try:
                self.period_s = (values['t_s'] - prev['t_s']) / (values['sample'] -
                                                                 prev['sample'])
            except (KeyError, TypeError, ZeroDivisionError):
                pass
        if value != bool(prev.get('i_m', 0.0) > 0.5):
            gap = values.get('sample', 0) - prev.get('sample', 0) > 1
            self._add(values.get('sample'), values.get('t_s'), value,
                      'data, after a gap' if gap else 'data')

    def on_controller(self, values: Mapping[str, float]) -> None:
        """A controller_status sample (dict of CONTROLLER_STATUS_FIELDS)."""
        self.controller = values
        self.counts[CONTROLLER_STATUS] += 1

    def on_flag(self, value: bool, clock_s: float | None = None) -> None:
        """A fault_flag message (carries no time: the transitions come from the data)."""
        self.counts[FAULT_FLAG] += 1
        self.flag = bool(value)

    def on_detector_diagnostics(self, values: Mapping[str, str]) -> None:
        """The detector's /diagnostics key values: the last transition as the data dated it."""
        t_text = values.get('last_transition_t_s', 'none')   # missing: as 'none'
        v_text = values.get('last_transition_i_m', 'none')
        if t_text in (None, 'none') or v_text in (None, 'none'):
            return
        try:
            t, v = float(t_text), bool(int(v_text))
        except ValueError:
            return
        sample = round(t / self.period_s) if self.period_s else None
        self._add(sample, t, v, 'detector')

    def _add(self, sample: Any, t_s: Any, value: bool, source: str) -> None:
        tol = 0.5 * (self.period_s or 1e-3)
        for i, (k, t, v, src) in enumerate(self.transitions):
            if v == value and t is not None and t_s is not None and (
                    abs(t - t_s) <= tol or (src == 'data, after a gap' and source == 'detector'
                                            and t_s <= t)):
                if source == 'detector' and src != 'data':   # the exact date wins
                    self.transitions[i] = (sample if sample is not None else k, t_s, value,
                                           source)
                return
        self.transitions.append((sample, t_s, value, source))
        self.transitions.sort(key=lambda tr: (tr[1] is None, tr[1] or 0.0))

    def silent(self) -> bool:
        """True while no message of any topic has arrived."""
        return not any(self.counts.values())

    def on_diagnostics(self, statuses: list) -> None:
        """A DiagnosticArray's statuses as (name, level, message, hardware_id, {key: value})."""
        self.counts[DIAGNOSTICS] += 1
        for name, level, message, hw, values in statuses:
            self.diagnostics[name] = (level, message, values, hw)
            if name == 'hydro_ftc/detector':
                self.on_detector_diagnostics(values)

    def rates(self, now: float, window_s: float = 2.0) -> dict[str, float]:
        """Messages per second per topic over the last ``window_s``."""
        self._rate_window.append((now, dict(self.counts)))
        while len(self._rate_window) > 1 and now - self._rate_window[0][0] > window_s:
            self._rate_window.popleft()
        t0, c0 = self._rate_window[0]
        dt = now - t0
        if dt <= 0.0:
            return {}
        return {k: (v - c0.get(k, 0)) / dt for k, v in self.counts.items()}

    def deadline_items(self) -> list:
        """[(status name, key, value)] of diagnostic values about deadlines / skipped ticks."""
        out = []
        for name, (_, _, values, _) in sorted(self.diagnostics.items()):
            for key, value in values.items():
                if any(w in key.lower() for w in DEADLINE_WORDS):
                    out.append((name, key, value))
        return out


def _num(v: Any, fmt: str = '.4g') -> str:
    return '-' if v is None else format(v, fmt)


def _silence_text(state: MonitorState, domain: Any, uptime_s: float, now: float | None = None
                  ) -> str:
    """'nothing received ...' when nothing ever arrived (or nothing for SILENCE_S), else ''."""
    where = f'ROS_DOMAIN_ID {domain}' if domain is not None else 'this domain'
    if state.silent():
        if uptime_s < SILENCE_S:
            return ''
        return (f'nothing received on {where} for {uptime_s:.0f} s: is a hydro_ftc graph '
                'running there? (hydro-ftc run reserves a domain of its own: start the monitor '
                'without --domain-id/ROS_DOMAIN_ID to find it, or pass --domain-id N / --run '
                'DIR)')
    if now is not None and state.last_rx is not None and now - state.last_rx > SILENCE_S:
        return f'no message on {where} for {now - state.last_rx:.0f} s (the graph stopped?)'
    return ''


def _stale_s(state: MonitorState, now: float | None) -> float | None:
    """Seconds since the last message when that is more than SILENCE_S (the graph ended or
    stalled: what is shown is the last received, not the present), else None."""
    if now is None or state.last_rx is None or now - state.last_rx <= SILENCE_S:
        return None
    return now - state.last_rx


def _transition_lines(state: MonitorState) -> list[str]:
    out = []
    for k, t, value, source in state.transitions[-MAX_TRANSITIONS:]:
        out.append(f'    t = {_num(t, ".4f")} s (sample {_num(k, ".0f")}) -> I_m = {int(value)}'
                   f'   [{source}]')
    if not state.transitions and state.joined_with:
        out.append('    I_m was already 1 when the monitor joined (the time follows from the '
                   "detector's /diagnostics)")
    return out


def render(state: MonitorState, uptime_s: float = 0.0, rates: Mapping[str, float] | None = None,
           color: bool = True, domain: Any = None, now: float | None = None) -> list[str]:
    """The screen (list of lines) for the current state; times are the data's simulated
    t_s (``uptime_s``: seconds since the monitor started, steady clock)."""
    def c(code: str, text: str) -> str:
        return f'{code}{text}{RESET}' if color else text

    det, ctl = state.detector or {}, state.controller or {}
    i_m = state.flag if state.flag is not None else (
        bool(det.get('i_m', 0.0) > 0.5) if det else None)
    stale = _stale_s(state, now)
    flag = '-' if i_m is None else (c(RED + BOLD, 'I_m = 1  FAULT') if i_m
                                    else c(GREEN, 'I_m = 0  ok'))
    if stale is not None and i_m is not None:  # never a live-looking FAULT after the end
        flag = c(YELLOW, f'STALE: last I_m = {int(i_m)}, no data for {stale:.0f} s (the values '
                         'below are the last received, not the present)')
    v3, vr = det.get('v3'), det.get('vr')
    ratio = v3 / vr if (v3 is not None and vr) else None
    raw = det.get('raw_violation')
    where = f'ROS_DOMAIN_ID {domain}   ' if domain is not None else ''
    lines = [c(BOLD, 'hydro_ftc monitor') + f'   {where}sample '
             f'{_num(det.get("sample"), ".0f")}   t = {_num(det.get("t_s"), ".3f")} s '
             f'(simulated)   up {uptime_s:.0f} s']
    quiet = _silence_text(state, domain, uptime_s, now)
    if quiet:
        lines.append('  ' + c(YELLOW, quiet))
    lines += [f'  {flag}',
              f'  V3 {_num(v3, ".4g")}   Vr {_num(vr, ".4g")}   V3/Vr {_num(ratio, ".3g")}'
              + (c(YELLOW, '   V3 > Vr') if raw and raw > 0.5 else ''),
              f'  theta_hat {_num(ctl.get("theta_hat"), ".4g")} m^3/(s sqrt(Pa))   '
              f'leak est {_num(ctl.get("leak_lpm_est"), ".3f")} L/min   '
              f'z1 {_num(None if ctl.get("z1_m") is None else ctl["z1_m"] * 1e3, ".3f")} mm   '
              f'FTC active {_num(ctl.get("ftc_active"), ".0f")}']
    trans = _transition_lines(state)
    lines.append('  flag transitions (simulated time):' + ('' if trans else ' none'))
    lines += trans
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


def plain_line(state: MonitorState, uptime_s: float = 0.0, domain: Any = None,
               now: float | None = None) -> str:
    """The one-line summary of ``--plain`` mode (``t=`` is the data's simulated time)."""
    det, ctl = state.detector or {}, state.controller or {}
    i_m = state.flag if state.flag is not None else (
        int(det['i_m'] > 0.5) if det else None)
    v3, vr = det.get('v3'), det.get('vr')
    ratio = v3 / vr if (v3 is not None and vr) else None
    misses = ' '.join(f'{k}={v}' for _, k, v in state.deadline_items())
    last = state.transitions[-1] if state.transitions else None
    trans = (f' last_transition t={_num(last[1], ".4f")} k={_num(last[0], ".0f")}'
             f'->{int(last[2])}' if last else '')
    quiet = _silence_text(state, domain, uptime_s, now)
    stale = '(stale)' if _stale_s(state, now) is not None and i_m is not None else ''
    return (f't={_num(det.get("t_s"), ".3f")} k={_num(det.get("sample"), ".0f")} '
            f'I_m={"-" if i_m is None else int(i_m)}{stale} '
            f'V3={_num(v3)} Vr={_num(vr)} V3/Vr={_num(ratio, ".3g")} '
            f'theta_hat={_num(ctl.get("theta_hat"))} '
            f'leak_est_lpm={_num(ctl.get("leak_lpm_est"), ".3f")}'
            f'{trans}' + (f' {misses}' if misses else '') + (f' ({quiet})' if quiet else ''))


def find_run_domains(lock_path: str | None = None) -> list:
    """``[(domain_id, pid, start time (epoch s), command line)]`` of the domain leases held
    right now by ``hydro-ftc run`` processes on this machine (newest first): the lock files
    of :func:`hydro_ftc.graph_env.allocate_domain` that a live process holds and whose holder
    line names a ``run`` command (test sessions and tools reserving a domain are left out)."""
    from hydro_ftc.graph_env import domain_locked, lock_dir
    out = []
    try:
        files = sorted(lock_dir(lock_path).glob('domain-*.lock'))
    except OSError:
        return out
    for path in files:
        try:
            domain = int(path.stem.split('-', 1)[1])
            text = path.read_text(errors='replace').strip()
            if not text or not domain_locked(domain, lock_path):
                continue
        except (OSError, ValueError):
            continue
        parts = text.split(' ', 2)
        cmd = parts[2] if len(parts) > 2 else ''
        words = cmd.split()
        if 'run' not in words or 'pytest' in cmd:
            continue
        try:
            pid, started = int(parts[0]), float(parts[1])
        except (IndexError, ValueError):
            pid, started = None, 0.0
        out.append((domain, pid, started, cmd))
    out.sort(key=lambda r: -r[2])
    return out


def choose_domain(args: Any, env: Mapping[str, str] | None = None, lock_path: str | None = None
                  ) -> tuple[int, str]:
    """``(domain id, how it was found)`` - see the module docstring for the order."""
    from ..core.loader import load_json
    env = os.environ if env is None else env
    if args.domain_id is not None:
        return args.domain_id, '--domain-id'
    if getattr(args, 'run', None):
        path = os.path.join(args.run, 'run.json')
        try:
            return int(load_json(path, 'run record')['domain_id']), f'{path} (domain_id)'
        except (ValueError, KeyError, TypeError) as exc:   # InputError: one line naming it
            raise SystemExit(f'hydro-ftc monitor: --run {args.run}: no domain_id in {path} '
                             f'({exc})') from None
    if env.get('ROS_DOMAIN_ID', '').strip():
        return int(env['ROS_DOMAIN_ID']), 'ROS_DOMAIN_ID'
    runs = find_run_domains(lock_path)
    if runs:
        domain, pid, _, cmd = runs[0]
        how = f'the domain lease of pid {pid}: {cmd}'
        if len(runs) > 1:
            how += ('; other runs now: ' + ', '.join(f'domain {d} (pid {p})'
                                                     for d, p, _, _ in runs[1:])
                    + ' - pick one with --domain-id')
        return domain, how
    return 0, 'the ROS default (no hydro-ftc run holds a domain on this machine)'


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='hydro-ftc monitor',
                                 description='live terminal view of a running hydro_ftc graph')
    ap.add_argument('--plain', action='store_true',
                    help='one line per second (default when stdout is not a terminal)')
    ap.add_argument('--rate', type=float, default=4.0, help='screen redraws per second')
    ap.add_argument('--use-sim-time', action='store_true', help='use /clock for node time')
    ap.add_argument('--domain-id', type=int, default=None,
                    help='ROS_DOMAIN_ID to join (default: ROS_DOMAIN_ID, else the domain of the '
                         'hydro-ftc run holding one on this machine, else 0)')
    ap.add_argument('--run', default=None, metavar='DIR',
                    help='join the domain recorded in DIR/run.json of a hydro-ftc run')
    return ap


def make_node(state: MonitorState, args: Any, out: Any, domain: Any = None) -> Any:
    """The monitor node (imports rclpy)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.task import Future
    from std_msgs.msg import Bool, Float64MultiArray

    from hydro_ftc.ros.qos import DIAGNOSTICS as DIAG_QOS
    from hydro_ftc.ros.qos import LATCHED, with_graph_lease
    from hydro_ftc.ros.messages import LayoutError, unpack

    light = with_graph_lease(QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                                        reliability=ReliabilityPolicy.BEST_EFFORT))

    class MonitorNode(Node):
        """Subscriptions fill ``state``; a timer redraws; ``stop`` never completes (the host
        runs it until a signal)."""

        def __init__(self) -> None:
            overrides = [Parameter('use_sim_time', Parameter.Type.BOOL, True)] \
                if args.use_sim_time else []
            super().__init__(NODE_NAME, parameter_overrides=overrides)
            self.stop = Future()
            self.plain = args.plain or not out.isatty()
            self.create_subscription(Float64MultiArray, DETECTOR_STATUS,
                                     self._array(state.on_detector, DETECTOR_STATUS_FIELDS),
                                     light)
            self.create_subscription(Float64MultiArray, CONTROLLER_STATUS,
                                     self._array(state.on_controller, CONTROLLER_STATUS_FIELDS),
                                     light)
            self.create_subscription(Bool, FAULT_FLAG, self._touch(lambda m: state.on_flag(m.data)),
                                     LATCHED)
            self.create_subscription(DiagnosticArray, DIAGNOSTICS, self._touch(self._diag),
                                     DIAG_QOS)
            self.started = time.monotonic()
            period = 1.0 if self.plain else 1.0 / max(0.2, min(args.rate, 50.0))
            # redraw on the steady clock: with use_sim_time and no /clock yet a ROS-time timer
            # would never fire
            self.create_timer(period, self.redraw, clock=Clock(clock_type=ClockType.STEADY_TIME))

        @staticmethod
        def _touch(callback: Callable[[Any], None]) -> Callable[[Any], None]:
            def cb(msg: Any) -> None:
                state.last_rx = time.monotonic()
                callback(msg)
            return cb

        @staticmethod
        def _array(callback: Callable[[Any], None], fields: Sequence[str]
                   ) -> Callable[[Any], None]:
            # 1-row or batched (controller_status): the latest row is shown
            def cb(msg: Any) -> None:
                state.last_rx = time.monotonic()
                values: dict[str, float] | None
                try:
                    values = unpack(msg)
                except LayoutError:
                    values = unpack(msg, fields) if not msg.layout.dim else None
                if values is not None:
                    callback(values)
            return cb

        def _diag(self, msg: Any) -> None:
            state.on_diagnostics([(s.name, int.from_bytes(s.level, 'little')
                                   if isinstance(s.level, bytes) else int(s.level),
                                   s.message, s.hardware_id,
                                   {kv.key: kv.value for kv in s.values})
                                  for s in msg.status])

        def redraw(self) -> None:
            now = time.monotonic()
            up = now - self.started
            if self.plain:
                out.write(plain_line(state, up, domain, now) + '\n')
            else:
                lines = render(state, up, state.rates(now), domain=domain, now=now)
                out.write(CLEAR + '\n'.join(lines) + '\n')
            out.flush()

    return MonitorNode()


def main(argv: list[str] | None = None) -> int:
    """Run the monitor until Ctrl-C / SIGTERM (hosted: :func:`hydro_ftc.ros.host.host`);
    returns 0."""
    from rclpy.utilities import remove_ros_args

    from .host import host

    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(remove_ros_args(['monitor'] + argv)[1:])
    domain, how = choose_domain(args)
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    print(f'hydro-ftc monitor: ROS_DOMAIN_ID {domain} ({how})', file=sys.stderr, flush=True)
    code = host([NODE_NAME], ['monitor'] + argv, classes={
        NODE_NAME: lambda: make_node(MonitorState(), args, sys.stdout, domain)})
    if not (args.plain or not sys.stdout.isatty()):
        sys.stdout.write('\n')
    return code


if __name__ == '__main__':
    sys.exit(main())
