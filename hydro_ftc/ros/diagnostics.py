"""The nodes' ``/diagnostics``, in the manner of ``diagnostic_updater`` (which has no rclpy port in
this environment): an :class:`Updater` holds named tasks, each filling a :class:`Status`
(summary level + message, key/value pairs); :meth:`Updater.update` runs every task and publishes
one ``diagnostic_msgs/DiagnosticArray`` stamped with the node's clock; with ``period_s`` it does
so on a steady-clock timer (wall time, whatever ``use_sim_time`` says).

One publisher per node (RELIABLE, VOLATILE, KEEP_LAST 10: :data:`hydro_ftc.ros.qos.DIAGNOSTICS`)
is shared by all its updaters, so a node may publish some tasks on a wall-clock timer and others
on its own schedule (the detector: every ``1/diagnostics_rate_hz`` *simulated* seconds, counted
in samples, so a lockstep run stays deterministic).

    updater = Updater(node, period_s=1.0)
    updater.add('hydro_ftc/plant', self._diagnose)     # def _diagnose(self, status): ...
    ...
    status.summary(Status.WARN, '3 ticks missed'); status.add('sample', k)
"""
from __future__ import annotations

from typing import Any, Callable, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ..core.topics import DIAGNOSTICS
from . import qos

HARDWARE_ID = 'hydro_ftc'


class Status:
    """One status being filled by a task (``diagnostic_updater.DiagnosticStatusWrapper``)."""

    OK = DiagnosticStatus.OK
    WARN = DiagnosticStatus.WARN
    ERROR = DiagnosticStatus.ERROR
    STALE = DiagnosticStatus.STALE

    def __init__(self, name: str, hardware_id: str = HARDWARE_ID) -> None:
        self.name = name
        self.hardware_id = hardware_id
        self.level = self.OK
        self.message = ''
        self.values: List[Tuple[str, str]] = []

    def summary(self, level: Any, message: str) -> None:
        """Set the level (``Status.OK`` ... ``STALE``) and the one-line message."""
        self.level, self.message = level, message

    def add(self, key: str, value: Any) -> None:
        """A key/value pair (the value as ``str(value)``)."""
        self.values.append((str(key), str(value)))

    def to_msg(self) -> DiagnosticStatus:
        return DiagnosticStatus(level=self.level, name=self.name, message=self.message,
                                hardware_id=self.hardware_id,
                                values=[KeyValue(key=k, value=v) for k, v in self.values])


def diagnostics_publisher(node: Any) -> Any:
    """The node's one ``/diagnostics`` publisher (created on first use)."""
    pub = getattr(node, '_hydro_diagnostics_pub', None)
    if pub is None:
        pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS, qos.DIAGNOSTICS)
        node._hydro_diagnostics_pub = pub
    return pub


class Updater:
    """Named tasks published together as one DiagnosticArray.

    ``period_s``: publish every ``period_s`` wall seconds (steady clock); ``None``: only when
    :meth:`update` is called. ``wrap`` wraps the timer callback (a node's input guard).
    """

    def __init__(self, node: Any, period_s: Optional[float] = None, hardware_id: str = HARDWARE_ID,
                 wrap: Optional[Callable] = None) -> None:
        self.node = node
        self.hardware_id = hardware_id
        self.tasks: List[Tuple[str, Callable[[Status], None]]] = []
        self.pub = diagnostics_publisher(node)
        self.timer = None
        if period_s is not None:
            from rclpy.clock import Clock, ClockType
            callback = self.update if wrap is None else wrap('diagnostics', self.update)
            self.timer = node.create_timer(period_s, callback,
                                           clock=Clock(clock_type=ClockType.STEADY_TIME))

    def add(self, name: str, task: Callable[[Status], None]) -> None:
        """Add a task: ``task(status)`` sets the summary and adds values."""
        self.tasks.append((name, task))

    def statuses(self) -> List[Status]:
        """Run every task; the filled statuses (tests, summaries)."""
        out = []
        for name, task in self.tasks:
            st = Status(name, self.hardware_id)
            task(st)
            out.append(st)
        return out

    def update(self) -> None:
        """Run every task and publish one DiagnosticArray (``force_update`` in the C++ API)."""
        arr = DiagnosticArray(status=[st.to_msg() for st in self.statuses()])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(arr)
