"""The EventsExecutor workaround of hydro_ftc/ros/spin.py runs callbacks and returns."""
import threading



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


TEARDOWN_SCRIPT = '''
import sys, time
import rclpy
from hydro_ftc.ros.spin import init, teardown
stop = init()
node = rclpy.create_node("teardown_test")
hang_s = float(sys.argv[1])
real_destroy = node.destroy_node
def destroy_node():
    time.sleep(hang_s)  # a teardown stuck (no Python signal handler runs in native code)
    return real_destroy()
node.destroy_node = destroy_node
teardown(node, stop, limit_s=float(sys.argv[2]))
time.sleep(3 * float(sys.argv[2]))  # a cancelled watchdog must not fire later
print("teardown done, rclpy ok:", rclpy.ok(), flush=True)
'''


def _run_teardown(hang_s: float, limit_s: float):
    import os
    import subprocess
    import sys
    return subprocess.run([sys.executable, '-c', TEARDOWN_SCRIPT, str(hang_s), str(limit_s)],
                          capture_output=True, text=True, timeout=120, env=dict(os.environ))


def test_a_hung_teardown_writes_its_stack_and_exits_with_the_teardown_code():
    from hydro_ftc.ros.spin import EXIT_TEARDOWN_HUNG
    proc = _run_teardown(hang_s=60.0, limit_s=0.5)
    assert proc.returncode == EXIT_TEARDOWN_HUNG, proc.stderr
    assert 'Timeout (0:00:00.500000)!' in proc.stderr
    # the stuck call is named: the sleep inside destroy_node, called by teardown
    assert 'in destroy_node' in proc.stderr and 'in teardown' in proc.stderr
    assert 'teardown done' not in proc.stdout


def test_a_teardown_within_its_limit_cancels_the_watchdog():
    proc = _run_teardown(hang_s=0.0, limit_s=0.5)
    assert proc.returncode == 0, proc.stderr
    assert 'teardown done, rclpy ok: False' in proc.stdout
    assert 'Timeout' not in proc.stderr


def test_the_teardown_runs_unguarded_without_a_real_descriptor(monkeypatch):
    """Without a stream that has a file descriptor (core.realtime.dump_stream, test_realtime.py)
    the teardown runs unguarded instead of raising."""
    import io
    import sys

    from hydro_ftc.core.realtime import dump_stream
    from hydro_ftc.ros import spin
    monkeypatch.setattr(sys, 'stderr', io.StringIO())
    monkeypatch.setattr(sys, '__stderr__', None)
    assert dump_stream() is None
    spin.teardown(None, limit_s=0.1)   # nothing to destroy; rclpy not initialised: no error
