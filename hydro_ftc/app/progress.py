"""Progress of ``hydro-ftc run``: a small rclpy node in the launcher and the console lines."""
import sys
import threading
from typing import TextIO


class Watcher:
    """An rclpy node ``hydro_ftc_run``: the plant's run status and the detector's I_m."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.signals import SignalHandlerOptions
        from rclpy.task import Future
        from std_msgs.msg import String

        from ..core import topics
        from ..ros import qos
        from ..core.topics import RUN_STATUS
        from ..ros.messages import parse_run_status
        from ..ros.spin import spin

        self._rclpy = rclpy
        self._parse = parse_run_status
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('hydro_ftc_run')
        self.status = {}
        self.i_m = None
        self.node.create_subscription(String, RUN_STATUS, self._on_status, qos.LATCHED)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag,
                                      qos.DIAGNOSTICS)
        self.stop = Future()
        self.thread = threading.Thread(target=spin, args=(self.node,),
                                       kwargs={'stop_future': self.stop}, daemon=True)
        self.thread.start()

    def _on_status(self, msg):
        self.status = self._parse(msg)

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name == 'hydro_ftc/detector':
                for kv in st.values:
                    if kv.key == 'I_m':
                        self.i_m = kv.value

    def node_names(self) -> set[str]:
        return set(self.node.get_node_names())

    def close(self) -> None:
        self.stop.set_result(None)
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown()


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
