"""``plot_bridge`` / ``hydro-ftc plot-bridge``: the graph's samples as named series, live.

Run: ``hydro-ftc plot-bridge [--every N] [--domain-id N]`` (or ``ros2 run hydro_ftc
plot_bridge``) next to a running graph. Subscribes the five per-sample topics of
:mod:`hydro_ftc.core.topics` (best effort, depth 1000: an observer never holds back the loop's
writers) and republishes every ``N``-th sample of each as ``sensor_msgs/JointState`` on
``/hydro/plot/<record>`` (:mod:`hydro_ftc.bag.plot_series`: ``name`` = the schema's fields,
``position`` = the values, ``header.stamp`` = t_k; the batched topics come out one message per
row). Foxglove (foxglove_bridge) and PlotJuggler (ROS2 topic subscriber) then plot every field
by name with the layouts of ``docs/layouts``. Publishers: reliable, volatile, keep-last 1000.

The messages are encoded by the project's CDR code and published serialized (no rclpy message
objects): measured cost in docs/notes.md §4 ("Plotting"). Ctrl-C / SIGTERM: exit 0.
"""
from __future__ import annotations

import argparse
import functools
import os
import sys
from typing import Any

from ..bag.plot_series import PLOT_SERIES, Bridge

NODE_NAME = 'hydro_plot_bridge'
DEPTH = 1000


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='hydro-ftc plot-bridge',
                                 description='republish the graph\'s samples as named series '
                                             '(sensor_msgs/JointState on /hydro/plot/*)')
    ap.add_argument('--every', type=int, default=1,
                    help='publish every N-th sample (default 1: all; 10 = 100 Hz at 1 kHz)')
    ap.add_argument('--domain-id', type=int, default=None, help='ROS_DOMAIN_ID to join')
    return ap


def make_node(every: int) -> Any:
    """The bridge node (imports rclpy): :class:`Bridge` between the subscriptions and the
    publishers; ``stop`` never completes (the host runs it until a signal)."""
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.task import Future
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from .qos import with_graph_lease
    sub_qos = with_graph_lease(QoSProfile(depth=DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT))
    pub_qos = QoSProfile(depth=DEPTH)  # KEEP_LAST, RELIABLE, VOLATILE

    class PlotBridgeNode(Node):
        def __init__(self) -> None:
            super().__init__(NODE_NAME)
            self.stop = Future()
            pubs = {s.topic: self.create_publisher(JointState, s.topic, pub_qos)
                    for s in PLOT_SERIES.values()}
            self.bridge = Bridge(lambda topic, data: pubs[topic].publish(data), every)
            for topic in PLOT_SERIES:
                self.create_subscription(Float64MultiArray, topic,
                                         functools.partial(self.bridge.on_message, topic),
                                         sub_qos, raw=True)
            self.get_logger().info(
                f'republishing every {self.bridge.every}. sample of {len(PLOT_SERIES)} topics '
                'on /hydro/plot/* (sensor_msgs/JointState)')

        def leaving(self) -> None:
            """Stopped by a signal: the totals."""
            self.get_logger().info(f'published {sum(self.bridge.published.values())} '
                                   f'messages; rejected {self.bridge.rejected}')
    return PlotBridgeNode()


def main(argv: list[str] | None = None) -> int:
    """Run the bridge until Ctrl-C / SIGTERM (hosted: :func:`hydro_ftc.ros.host.host`);
    returns 0."""
    from rclpy.utilities import remove_ros_args

    from .host import host

    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(remove_ros_args(['plot_bridge'] + argv)[1:])
    if args.domain_id is not None:
        os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
    return host([NODE_NAME], ['plot_bridge'] + argv,
                classes={NODE_NAME: lambda: make_node(args.every)})


if __name__ == '__main__':
    sys.exit(main())
