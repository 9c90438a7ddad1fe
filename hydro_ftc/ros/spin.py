"""The one place that spins nodes: EventsExecutor with the workaround for this rclpy build.

``EventsExecutor().spin()`` never runs a callback in the PyPI rclpy 7.1.6 build and burns a
core (docs/notes.md §1). ``spin_until_future_complete`` on a future that never completes,
in a loop under ``rclpy.ok()``, works and still lets Ctrl-C raise KeyboardInterrupt.
"""
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.task import Future


def make_executor():
    """The executor every hydro_ftc node uses."""
    return EventsExecutor()


def spin(nodes, executor=None, stop_future=None, chunk_s=1e9):
    """Spin ``nodes`` (a node or a list) until ``stop_future`` completes or rclpy shuts down.

    Returns the executor so that callers can remove/destroy nodes afterwards.
    """
    if not isinstance(nodes, (list, tuple)):
        nodes = [nodes]
    executor = executor or make_executor()
    for node in nodes:
        executor.add_node(node)
    future = stop_future if stop_future is not None else Future()
    while rclpy.ok() and not future.done():
        executor.spin_until_future_complete(future, timeout_sec=chunk_s)
    return executor
