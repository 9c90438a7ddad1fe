"""The EventsExecutor workaround of hydro_ftc/ros/spin.py runs callbacks and returns."""
import threading

import pytest

from hydro_ftc.graph_env import apply_to_current_process

pytestmark = pytest.mark.graph  # starts ROS 2 processes / DDS participants

apply_to_current_process()


def test_spin_runs_a_timer_and_a_subscription_callback():
    import rclpy
    from rclpy.task import Future
    from std_msgs.msg import Int32

    from hydro_ftc.ros.spin import make_executor, spin

    rclpy.init()
    try:
        node = rclpy.create_node('spin_test')
        got = []
        done = Future()
        pub = node.create_publisher(Int32, 'spin_test', 10)

        def on_msg(msg):
            got.append(msg.data)
            if len(got) >= 3:
                done.set_result(True)
        node.create_subscription(Int32, 'spin_test', on_msg, 10)
        count = [0]

        def tick():
            count[0] += 1
            pub.publish(Int32(data=count[0]))
        node.create_timer(0.01, tick)
        watchdog = threading.Timer(120.0, lambda: done.done() or done.set_result(False))
        watchdog.start()  # against a hang only
        executor = spin(node, executor=make_executor(), stop_future=done)
        watchdog.cancel()
        assert done.result() is True
        assert count[0] >= 3 and got[:3] == [1, 2, 3]
        executor.remove_node(node)
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
