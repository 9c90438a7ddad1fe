"""A ROS tool with Fast DDS's stock settings on a graph's domain - as ``ros2 bag play`` or any
node started without the project's DDS profile - publishing oversize states (issue 14, case 5).

    python test/stock_intruder.py MB        (ROS_DOMAIN_ID from the environment)

Publishes two ``MB`` MB ``Float64MultiArray`` on ``/hydro/state`` once 3 readers (controller,
detector, an observer) matched it, prints ``sent matched=N``, then stays on the graph (its
reliable writer keeps the samples) until its stdin is closed. Started by
:func:`start_stock_intruder` (test/test_graph_traffic.py, benchmarks/bench_oversize_graph.py).
"""
import math
import os
import subprocess
import sys
import time
from pathlib import Path


def start_stock_intruder(domain_id, mb):
    """The intruder process on ``domain_id``, without the project's profile (the caller closes
    its stdin to end it)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from hydro_ftc.graph_env import MARK_VAR, USER_PROFILE_VARS
    env = {k: v for k, v in os.environ.items() if k not in (*USER_PROFILE_VARS, MARK_VAR)}
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return subprocess.Popen([sys.executable, __file__, str(mb)], env=env, text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE)


def main(mb):
    import rclpy
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from hydro_ftc.core import topics
    from hydro_ftc.ros import qos
    rclpy.init()
    node = rclpy.create_node('intruder')
    pub = node.create_publisher(Float64MultiArray, topics.STATE, qos.SAMPLE_PUB)
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    big = Float64MultiArray()
    n = len(topics.STATE_FIELDS)
    big.layout.dim = [MultiArrayDimension(label=','.join(topics.STATE_FIELDS), size=n, stride=n)]
    big.data = [math.pi] * int(mb * (1 << 17))  # 8 bytes each
    for _ in range(2):
        pub.publish(big)
    print(f'sent matched={pub.get_subscription_count()}', flush=True)
    sys.stdin.read()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    sys.exit(main(float(sys.argv[1])))
