"""Progress of ``hydro-ftc run``: a small rclpy node in the launcher and the console lines."""
from __future__ import annotations

import sys
import threading
import time
from typing import Any, Callable, TextIO


class Watcher:
    """An rclpy node ``hydro_ftc_run`` (appended to ``nodes``, destroyed by the launcher's
    :func:`hydro_ftc.ros.host.rclpy_process`): the plant's run status and the detector's I_m."""

    def __init__(self, nodes: list) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.task import Future
        from std_msgs.msg import String

        from ..core import topics
        from ..ros import qos
        from ..core.topics import RUN_STATUS
        from ..core.topics import parse_run_status
        from ..ros.spin import spin

        self._parse = parse_run_status
        self.node = rclpy.create_node('hydro_ftc_run')
        nodes.append(self.node)
        self.status = {}
        from ..core.traffic import RunAnnouncements
        self.runs = RunAnnouncements()  # the run followed: the controller's and detector's rule
        self.run_id: str | None = None
        self.ignored = 0     # statuses of no or another run, left out
        self.i_m = None
        self.node.create_subscription(String, RUN_STATUS, self._on_status, qos.LATCHED)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag,
                                      qos.DIAGNOSTICS)
        self.stop = Future()
        self.thread = threading.Thread(target=spin, args=(self.node,),
                                       kwargs={'stop_future': self.stop}, daemon=True)
        self.thread.start()

    def _on_status(self, msg: Any) -> None:
        """Follow the plant's run as the controller and detector do
        (:class:`hydro_ftc.core.traffic.RunAnnouncements`): a status without a run id or of
        another run - a stray publisher's "aborted", a bag played back, a leftover tool's
        latched ``waiting`` of a run that never ran - neither replaces the run's status nor
        ends it (issue 14, case 3; issue 27, case 7)."""
        from ..core.engine import InvalidRecord
        from ..ros.peers import announced_by_plant
        status = self._parse(str(msg.data))
        try:
            action, replaced = self.runs.judge(
                str(status.get('state')), status.get('run_id'), time.monotonic(),
                vouched=lambda run_id: announced_by_plant(self.node, run_id))
        except InvalidRecord:
            self.ignored += 1
            return
        if action == 'ignore':
            self.ignored += 1
            return
        self.ignored += replaced is not None
        self.run_id = self.runs.run_id
        self.status = status

    def _on_diag(self, msg: Any) -> None:
        for st in msg.status:
            if st.name == 'hydro_ftc/detector':
                for kv in st.values:
                    if kv.key == 'I_m':
                        self.i_m = kv.value

    def node_names(self) -> set[str]:
        return set(self.node.get_node_names())

    def close(self) -> None:
        """Stop the spin thread (the launcher, after writing run.json; its node is destroyed
        within :data:`hydro_ftc.ros.spin.TEARDOWN_LIMIT_S` after that, else the stacks and
        exit 1)."""
        self.stop.set_result(None)
        self.thread.join(timeout=5.0)


class Console:
    """``[hydro-ftc run] ...`` lines on stderr: progress unless quiet, errors always."""

    PREFIX = '[hydro-ftc run]'

    def __init__(self, quiet: bool = False, stream: TextIO | None = None) -> None:
        self.quiet = quiet
        self.stream = stream or sys.stderr

    def say(self, text: str) -> None:
        if not self.quiet:
            self.error(text)

    def error(self, text: str) -> None:
        try:
            print(f'{self.PREFIX} {text}', file=self.stream, flush=True)
        except OSError:
            pass


class Progress:
    """One progress line about every ``period_s`` (simulated time, RTF, I_m, state) with the
    wall-clock time left at the RTF of the last interval (ETA)."""

    def __init__(self, console: Console, duration_s: float, now: float,
                 period_s: float = 1.0) -> None:
        self.console = console
        self.duration_s = duration_s
        self.period_s = period_s
        self._last = (now, 0.0)

    def update(self, now: float, sim_s: float, i_m: float | None, state: str | None) -> None:
        t_last, sim_last = self._last
        if now - t_last < self.period_s:
            return
        rtf = (sim_s - sim_last) / (now - t_last)
        self._last = (now, sim_s)
        left = max(self.duration_s - sim_s, 0.0)
        eta = f'ETA {left / rtf:.0f} s' if rtf > 0 else 'ETA -'
        self.console.say(f't = {sim_s:7.2f} / {self.duration_s:g} s   RTF {rtf:5.2f}x   '
                         f'{eta}   I_m = {i_m if i_m is not None else "-"}   '
                         f'[{state or "starting"}]')


def _count(n: int) -> str:
    return f'{n:,}'


def _eta(s: float) -> str:
    if s != s or s < 0:
        return '?'
    if s < 1.0:
        return f'{s:.1f} s'
    s = int(round(s))
    return f'{s // 60}:{s % 60:02d}' if s >= 60 else f'{s} s'


class PublishProgress:
    """What ``hydro-ftc replay --publish`` is doing, on ``stream`` (stderr): the discovery wait
    (how many of the topics have a subscriber yet, which have none when it gives up), then
    about every ``every_s`` wall seconds how far it is - messages published of the bag's,
    recorded time published of the bag's span, message rate, speed against the recorded timing
    (1.00x = as recorded) and the time left at the speed so far (ETA) - and a closing line.

    On a terminal the progress line is rewritten in place every 0.5 s; otherwise a line every
    ``every_s`` (2 s, as ``analyze``). ``quiet``: nothing but the closing line.
    ``total`` / ``span_s``: the bag's message count and recorded duration of the published
    topics (None when the bag has no metadata: the line then leaves out the percentages).
    """

    PREFIX = 'hydro-ftc replay:'

    def __init__(self, total: int | None = None, span_s: float | None = None,
                 rate: float = 1.0, stream: TextIO | None = None, quiet: bool = False,
                 every_s: float | None = None,
                 clock: Callable[[], float] | None = None) -> None:
        import time
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self.every_s = every_s if every_s is not None else (0.5 if self.tty else 2.0)
        self.clock = clock or time.monotonic
        self.total, self.span_s, self.rate = total, span_s, rate
        self.quiet = quiet
        self.t0: float | None = None
        self._due: float | None = None

    def _write(self, text: str, final: bool = True) -> None:
        try:
            if self.tty:
                self.stream.write('\r' + text + '\x1b[K' + ('\n' if final else ''))
            else:
                self.stream.write(text + '\n')
            self.stream.flush()
        except OSError:
            pass

    def say(self, text: str) -> None:
        """A line of its own (not while quiet)."""
        if not self.quiet:
            self._write(f'{self.PREFIX} {text}')     # on a tty: over the progress line

    def waiting(self, matched: int, topics: int, waited_s: float, wait_s: float) -> None:
        """During the discovery wait: ``matched`` of ``topics`` have a subscriber."""
        self.say(f'waiting for subscribers (DDS discovery, at most {wait_s:g} s): '
                 f'{matched} of {topics} topics have one after {waited_s:.1f} s')

    def start(self, unmatched: list[str], topics: int, waited_s: float) -> None:
        """Publishing starts; ``unmatched``: the topics nobody subscribed to in time."""
        if unmatched:
            shown = ', '.join(unmatched[:5]) + (f' (+{len(unmatched) - 5} more)'
                                                if len(unmatched) > 5 else '')
            who = (f'{topics - len(unmatched)} of {topics} topics have a subscriber after '
                   f'{waited_s:.1f} s; none on {shown} (their messages reach nobody; --wait-s '
                   'waits longer)')
        else:
            who = f'every topic ({topics}) has a subscriber after {waited_s:.1f} s'
        what = ''
        if self.total is not None and self.span_s is not None:
            what = (f'; publishing {_count(self.total)} messages over {self.span_s:.2f} s of '
                    f'recorded time at {self.rate:g}x (about {_eta(self.span_s / self.rate)})')
        self.say(who + what)
        self.t0 = self.clock()
        self._due = self.t0 + self.every_s

    def line(self, count: int, bag_s: float) -> str:
        """The progress line after ``count`` messages up to ``bag_s`` s of recorded time."""
        wall = max(self.clock() - (self.t0 if self.t0 is not None else self.clock()), 1e-9)
        speed = bag_s / wall
        parts = [f'{_count(count)}' + (f' of {_count(self.total)} messages '
                                        f'({100.0 * count / self.total:.1f} %)'
                                        if self.total else ' messages')]
        parts.append(f't = {bag_s:.2f}' + (f' of {self.span_s:.2f} s' if self.span_s else ' s')
                     + ' of the bag')
        parts.append(f'{count / wall:,.0f} msg/s')
        parts.append(f'{speed:.2f}x')
        if self.span_s:
            left = (self.span_s - bag_s) / speed if speed > 0 else float('nan')
            parts.append(f'ETA {_eta(max(left, 0.0))}')
        return ', '.join(parts)

    def update(self, count: int, bag_s: float) -> None:
        """After each message (cheap: prints only when a line is due)."""
        if self.quiet or self._due is None:
            return
        now = self.clock()
        if now < self._due:
            return
        self._due = now + self.every_s
        self._write(f'{self.PREFIX} {self.line(count, bag_s)}', final=not self.tty)

    def finish(self, count: int, bag_s: float, interrupted: bool = False,
               left_out: int = 0) -> None:
        """The closing line (also when quiet): what was published, in how long, and how many
        oversize messages were left out (``hydro_ftc.ros.bag_player.too_large_to_republish``)."""
        from ..core.traffic import MAX_MESSAGE_BYTES
        wall = self.clock() - self.t0 if self.t0 is not None else 0.0
        how = 'interrupted after publishing' if interrupted else 'published'
        span = f' of {self.span_s:.2f}' if self.span_s else ''
        out = (f'; left out {_count(left_out)} message(s) of more than {MAX_MESSAGE_BYTES} '
               'bytes on per-sample topics (every hydro_ftc node rejects them as oversize)'
               if left_out else '')
        self._write(f'{self.PREFIX} {how} {_count(count)} messages (t = {bag_s:.2f}{span} s of '
                    f'the bag) in {wall:.1f} s{out}')
