"""``monitor`` / ``hydro-ftc monitor``: live terminal view of a running hydro_ftc graph.

Run: ``hydro-ftc monitor [--plain] [--rate HZ] [--use-sim-time] [--domain-id N | --run DIR]
[--ros-args ...]``. Subscribes ``/hydro/detector_status`` and ``/hydro/controller_status``
(BEST_EFFORT, depth 10: an observer never holds back the loop's reliable writers; of a batch
the last row is shown), ``/hydro/fault_flag`` (transient local: the current I_m at once) and
``/diagnostics``; what it shows, dated by the data's simulated time, is
:mod:`hydro_ftc.analysis.monitor_view`: an ANSI screen redrawn ``--rate`` times a second on a
terminal, else (or with ``--plain``) one line per second. Ctrl-C or SIGTERM: exit 0.
``--use-sim-time`` sets the node's ``use_sim_time``. Discovery stays on localhost; the domain
is :func:`hydro_ftc.graph_env.choose_domain`'s (printed).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any, Callable, Sequence

from ..analysis.monitor_view import CLEAR, MonitorState, plain_line, render
from ..core.topics import (CONTROLLER_STATUS, CONTROLLER_STATUS_FIELDS, DETECTOR_STATUS,
                           DETECTOR_STATUS_FIELDS, DIAGNOSTICS, FAULT_FLAG)
from ..graph_env import choose_domain

NODE_NAME = 'hydro_monitor'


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
