"""A ROS tool with Fast DDS's stock settings on a graph's domain - as ``ros2 bag play`` or any
node started without the project's DDS profile - publishing oversize states (issue 14, case 5).

    python test/stock_intruder.py MB [graph|default]   (ROS_DOMAIN_ID from the environment)

Serializes two ``MB`` MB ``Float64MultiArray`` before it joins the graph (a bag player
publishes serialized bytes) and prints ``serialized``; prints ``matched N`` once 3 readers of
``/hydro/state`` (controller, detector, an observer) are on the graph and N of them matched
it, publishes them on a line ``go`` on stdin, prints ``sent matched=N``, then stays on the
graph (its reliable writer keeps the samples) until its stdin is closed. Its QoS: ``graph`` =
the graph's own per-sample profile (``ros2 bag play`` of a bag recorded from the graph replays
the offered profile), ``default`` = rclpy's default (``ros2 topic pub``, a node with default
QoS, a bag whose publishers offered the default: an infinite liveliness lease, which the
graph's readers never match). Driven by :class:`StockIntruder` (test/test_graph_traffic.py,
benchmarks/bench_oversize_graph.py).
"""
import math
import os
import subprocess
import sys
import time
from pathlib import Path


class StockIntruder:
    """The intruder process on ``domain_id``, without the project's profile: started at once
    (it serializes its samples - returning once that is done - and joins the graph), :meth:`go`
    makes it publish, :meth:`close` ends it."""

    def __init__(self, domain_id, mb, qos='graph'):
        sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
        from hydro_ftc.graph_env import MARK_VAR, USER_PROFILE_VARS
        env = {k: v for k, v in os.environ.items() if k not in (*USER_PROFILE_VARS, MARK_VAR)}
        env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        self.proc = subprocess.Popen([sys.executable, __file__, str(mb), qos], env=env, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        # the samples are serialized before the caller starts its run: building 64 MB is a CPU
        # load of its own, not the stray traffic under test
        self.lines = [self.proc.stdout.readline().strip()]

    def go(self):
        """Publish once matched; the lines it printed (``matched N``, ``sent matched=N``)."""
        self.lines.append(self.proc.stdout.readline().strip())
        self.proc.stdin.write('go\n')
        self.proc.stdin.flush()
        self.lines.append(self.proc.stdout.readline().strip())
        return self.lines

    def close(self):
        self.proc.stdin.close()
        self.proc.wait(30)


def main(mb, qos_name='graph'):
    import rclpy
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from hydro_ftc.core import topics
    from hydro_ftc.ros import qos
    from rclpy.serialization import serialize_message
    big = Float64MultiArray()
    n = len(topics.STATE_FIELDS)
    big.layout.dim = [MultiArrayDimension(label=','.join(topics.STATE_FIELDS), size=n, stride=n)]
    big.data = [math.pi] * int(mb * (1 << 17))  # 8 bytes each
    wire = serialize_message(big)  # as a bag player: serialized bytes, made before the run
    del big
    print('serialized', flush=True)
    rclpy.init()
    node = rclpy.create_node('intruder')
    profile = {'graph': qos.SAMPLE_PUB, 'default': 10}[qos_name]
    pub = node.create_publisher(Float64MultiArray, topics.STATE, profile)
    deadline = time.monotonic() + 60
    if qos_name == 'graph':
        while pub.get_subscription_count() < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
    else:  # nothing will match: wait until the readers are there, then for their matching
        while node.count_subscribers(topics.STATE) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(1.0)
    print(f'matched {pub.get_subscription_count()}', flush=True)
    sys.stdin.readline()  # 'go'
    for _ in range(2):
        pub.publish(wire)
    print(f'sent matched={pub.get_subscription_count()}', flush=True)
    sys.stdin.read()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    sys.exit(main(float(sys.argv[1]), *sys.argv[2:3]))
