"""A ROS tool with Fast DDS's stock settings on a graph's domain - as ``ros2 bag play`` or any
node started without the project's DDS profile - publishing oversize states (issue 14, case 5).

    python test/stock_intruder.py MB        (ROS_DOMAIN_ID from the environment)

Serializes two ``MB`` MB ``Float64MultiArray`` before it joins the graph (a bag player publishes
serialized bytes), prints ``matched N`` once 3 readers of ``/hydro/state`` (controller,
detector, an observer) matched it, publishes them on a line ``go`` on stdin, prints
``sent matched=N``, then stays on the graph (its reliable writer keeps the samples) until its
stdin is closed. Driven by :class:`StockIntruder`
(test/test_graph_traffic.py, benchmarks/bench_oversize_graph.py).
"""
import math
import os
import subprocess
import sys
import time
from pathlib import Path


class StockIntruder:
    """The intruder process on ``domain_id``, without the project's profile: started at once
    (it serializes its samples and joins the graph), :meth:`go` makes it publish, :meth:`close`
    ends it."""

    def __init__(self, domain_id, mb):
        sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
        from hydro_ftc.graph_env import MARK_VAR, USER_PROFILE_VARS
        env = {k: v for k, v in os.environ.items() if k not in (*USER_PROFILE_VARS, MARK_VAR)}
        env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        self.proc = subprocess.Popen([sys.executable, __file__, str(mb)], env=env, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self.lines = []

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


def main(mb):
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
    rclpy.init()
    node = rclpy.create_node('intruder')
    pub = node.create_publisher(Float64MultiArray, topics.STATE, qos.SAMPLE_PUB)
    deadline = time.monotonic() + 60
    while pub.get_subscription_count() < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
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
    sys.exit(main(float(sys.argv[1])))
