"""The one place that spins nodes: EventsExecutor with the workaround for this rclpy build, and
the one way a node is stopped by a signal.

``EventsExecutor().spin()`` never runs a callback in the PyPI rclpy 7.1.6 build and burns a
core (docs/notes.md §1); ``spin_until_future_complete`` on a future, in chunks of ``chunk_s``
under ``rclpy.ok()``, works. Signals (:class:`StopSignals`, :func:`init`): rclpy is initialised
*without* its handlers, whose ``KeyboardInterrupt`` could land inside any callback or native
code (docs/notes.md §4, "Started by hand"); SIGINT/SIGTERM/SIGHUP only set a flag, :func:`spin`
returns within ``chunk_s`` of it and the caller tears down in order. Later signals are counted,
not acted on; after the teardown :meth:`StopSignals.ignore` keeps one arriving during Python's
finalization from killing the process.
"""
import faulthandler
import signal
from typing import Any, Sequence

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.task import Future

from ..core.realtime import dump_stream

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
SIGNAL_POLL_S = 0.1
"""How often :func:`spin` looks at the stop flag (s): the latency of a Ctrl-C."""
TEARDOWN_LIMIT_S = 10.0
"""How long :func:`teardown` (destroying the nodes, shutting rclpy down) may take (s) before
the process writes every thread's Python stack to stderr and exits with
:data:`EXIT_TEARDOWN_HUNG` (a stop signal cannot cut a teardown short; docs/security.md)."""
EXIT_TEARDOWN_HUNG = 1
"""The exit code after :data:`TEARDOWN_LIMIT_S` (``faulthandler``'s watchdog exits with 1)."""


class StopSignals:
    """SIGINT, SIGTERM and SIGHUP as a stop request: ``received`` (signal numbers in order),
    ``bool(self)`` once one came. The handler only appends to a list - it may run between any
    two bytecodes of a callback, so it takes no lock and raises nothing.

    ``install()`` replaces the handlers (main thread only; returns self), ``restore()`` puts
    the ones before it back (a process that goes on after its nodes: the launcher, the CLI).
    """

    def __init__(self, signals: Sequence[int] = STOP_SIGNALS) -> None:
        self.signals = tuple(signals)
        self.received = []
        self._old: dict = {}

    def __bool__(self) -> bool:
        return bool(self.received)

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.received.append(signum)

    def install(self) -> 'StopSignals':
        self._old = {s: signal.signal(s, self._on_signal) for s in self.signals}
        return self

    def restore(self) -> None:
        for s, handler in self._old.items():
            signal.signal(s, handler)

    def ignore(self) -> None:
        """SIG_IGN from now on (call after the teardown): Python's finalization resets every
        Python-level handler to SIG_DFL, so a late second SIGINT would otherwise kill the
        exiting process (exit -2 under launch); an ignored signal stays ignored."""
        for s in self.signals:
            signal.signal(s, signal.SIG_IGN)

    def describe(self) -> str:
        """'SIGINT x2, SIGTERM' of what was received ('' if nothing)."""
        names = [signal.Signals(s).name for s in self.received]
        out = []
        for name in dict.fromkeys(names):
            n = names.count(name)
            out.append(name if n == 1 else f'{name} x{n}')
        return ', '.join(out)


def init(args: list[str] | None = None, **kwargs: Any) -> StopSignals:
    """``rclpy.init`` without rclpy's signal handlers, and :class:`StopSignals` installed
    (returned). Use with :func:`spin` (``stop_signals=``)."""
    from rclpy.signals import SignalHandlerOptions
    stop = StopSignals().install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO, **kwargs)
    return stop


def make_executor() -> Any:
    """The executor every hydro_ftc node uses."""
    return EventsExecutor()


def spin(nodes: Any, executor: Any = None, stop_future: Future | None = None,
         chunk_s: float | None = None, stop_signals: StopSignals | None = None) -> Any:
    """Spin ``nodes`` (a node or a list) until ``stop_future`` completes, rclpy shuts down or
    ``stop_signals`` (a :class:`StopSignals`) received a signal.

    Returns the executor so that callers can remove/destroy nodes afterwards.
    """
    if not isinstance(nodes, (list, tuple)):
        nodes = [nodes]
    executor = executor or make_executor()
    for node in nodes:
        executor.add_node(node)
    future = stop_future if stop_future is not None else Future()
    if chunk_s is None:
        chunk_s = SIGNAL_POLL_S if stop_signals is not None else 1e9
    while rclpy.ok() and not future.done() and not stop_signals:
        executor.spin_until_future_complete(future, timeout_sec=chunk_s)
    return executor


def teardown(node: Any, stop_signals: StopSignals | None = None,
             limit_s: float = TEARDOWN_LIMIT_S) -> None:
    """Destroy ``node`` (a node, a list of nodes - the last first - or None) and shut rclpy
    down, in that order, within ``limit_s``; then ignore the stop signals
    (:meth:`StopSignals.ignore`).

    The limit is ``faulthandler``'s watchdog (a C thread, no GIL needed): after ``limit_s`` it
    writes every Python thread's stack to stderr ("Timeout (0:00:10)!", the stuck call last)
    and exits with :data:`EXIT_TEARDOWN_HUNG`, which the supervisor reports by name (to
    :func:`~hydro_ftc.core.realtime.dump_stream`; none: the teardown runs unguarded)."""
    stream = dump_stream()
    if stream is not None:
        faulthandler.dump_traceback_later(limit_s, exit=True, file=stream)
    try:
        nodes = list(node) if isinstance(node, (list, tuple)) else [node]
        for each in reversed(nodes):
            if each is not None:
                each.destroy_node()
        rclpy.try_shutdown()
    finally:
        if stream is not None:
            faulthandler.cancel_dump_traceback_later()
    if stop_signals is not None:
        stop_signals.ignore()
