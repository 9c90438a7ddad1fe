"""The process that hosts nodes: one node (``ros2 run hydro_ftc plant``) or any subset of the
graph in one process on one executor (``ros2 run hydro_ftc graph``, ``hydro-ftc run
--compose``, the launch file's ``compose:=true``).

Everything process-global lives here, never in a node: the DDS confinement, parameter
validation before anything starts (exit 2 with the ParameterError text), realtime SCHED_FIFO
and the CPU latency request (before ``rclpy.init``, so every DDS thread inherits them), rclpy
init without its signal handlers (:func:`hydro_ftc.ros.spin.init`), the garbage-collector
freeze, the one executor, the stop on a signal and the teardown.

A hosted node (:class:`Hosted`) ends with a code: a loop node when its ``stop`` future
completes (0 at the end of the run, else its failure), the recorder only when its bag writer
failed (:data:`~hydro_ftc.ros.recorder_node.EXIT_WRITE_ERROR`). Each end is printed as one
line ``HYDRO_FTC_NODE_EXIT {"node": NAME, "code": CODE}`` (:data:`NODE_EXIT_TAG`: how the
supervisor of ``hydro-ftc run`` tells the nodes of one process apart). The process runs until

* a hosted node ends with a non-zero code: the run fails with that node's name, the others
  are stopped as by a signal, the process exits with that code;
* every hosted loop node has ended (0): the recorder, if hosted, drains what is still queued
  for it (:func:`drain`), then the process exits 0;
* SIGINT/SIGTERM/SIGHUP: each loop node still running is told (``leaving`` - the controller's
  command publisher goes first - and its partial batches are flushed and acknowledged), the
  recorder drains, the bag is closed; exit 0.

Then every node is destroyed (the recorder last: its bag closed first) and rclpy shut down
within :data:`~hydro_ftc.ros.spin.TEARDOWN_LIMIT_S`.
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from contextlib import contextmanager
from typing import Any, Iterator, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.task import Future

from ..graph_env import confine_current_process
from ..core.intra_process import IntraProcessBus
from ..core.realtime import quiet_garbage_collector, realtime_setup
from ..core.topics import DIAGNOSTICS
from .peers import steady_clock, wait_all_acked
from ..core.node_params import NODE_GROUPS, startup_or_exit
from .spin import SIGNAL_POLL_S, StopSignals, init, make_executor, teardown

LOOP_NODES = ('plant', 'controller', 'detector')
HOSTABLE = LOOP_NODES + ('recorder',)
NODE_EXIT_TAG = 'HYDRO_FTC_NODE_EXIT '
"""Prefix of the line a host prints when one of its nodes ends (JSON ``node``, ``code``)."""
DRAIN_QUIET_S = 0.3
"""The recorder has drained once it received nothing for this long (s)."""
DRAIN_LIMIT_S = 5.0
"""The longest the recorder drains after the loop nodes ended (s)."""
ACK_WAIT_ON_STOP_S = 1.0
"""After a signal: how long a loop node's flushed batches may take to be acknowledged (s)."""


NODE_CLASSES = {'plant': 'plant_node.PlantNode', 'controller': 'controller_node.ControllerNode',
                'detector': 'detector_node.DetectorNode', 'recorder': 'recorder_node.RecorderNode'}
"""The class of each hostable node, imported when hosted (``module.Class`` in this package)."""


def _node_class(name: str) -> Any:
    module, cls = NODE_CLASSES[name].split('.')
    return getattr(importlib.import_module(f'.{module}', __package__), cls)


class Hosted:
    """One node of a host process: its name, the node, and how it ends."""

    def __init__(self, name: str, node: Any) -> None:
        self.name, self.node = name, node
        self.loop = name != 'recorder'
        self.reported = False

    def code(self) -> int | None:
        """The node's end code, None while it runs (the recorder: only a write failure)."""
        if self.loop:
            return int(self.node.stop.result() or 0) if self.node.stop.done() else None
        if self.node.fatal is not None:
            from .recorder_node import EXIT_WRITE_ERROR
            return EXIT_WRITE_ERROR
        return None

    def report(self) -> None:
        """Print the node's exit line once it ended."""
        code = self.code()
        if code is not None and not self.reported:
            self.reported = True
            print(NODE_EXIT_TAG + json.dumps({'node': self.name, 'code': code}), flush=True)

    def stop_early(self, why: str, executor: Any, ticker: 'Ticker') -> None:
        """A loop node still running when the process stops (a signal, another node failed):
        ``leaving()`` if it has one (then one tick of spinning: the executor holds a destroyed
        publisher until it spins again, and the plant must see the controller's go at once),
        then its partial batches flushed and acknowledged."""
        if not self.loop or self.node.stop.done() or not rclpy.ok():
            return
        self.node.get_logger().info(f'stopped by {why}')
        inputs = getattr(self.node, 'inputs', None)
        if inputs is not None:  # no more input: composed, the executor spins on (drain)
            inputs.closed = True
        leaving = getattr(self.node, 'leaving', None)
        if leaving is not None:
            leaving()
            ticker.spin(executor)
        flush = getattr(self.node, 'flush_batches', None)
        if flush is not None:  # the partial batches are not lost (reliable: delivered first)
            wait_all_acked(flush(), total_s=ACK_WAIT_ON_STOP_S)

    def close(self) -> None:
        """The recorder's bag closed (and a writer failure reported); nothing for the others."""
        if self.loop:
            return
        from .recorder_node import report_fatal
        reported = self.node.fatal is not None
        if reported:
            report_fatal(self.node)
        self.node.close()
        if self.node.fatal is not None and not reported:  # failed while closing
            report_fatal(self.node)


class Ticker:
    """A steady-clock timer on ``node`` completing :attr:`future` every ``period_s``, made
    once (creating and destroying timers while spinning churns the executor's entities).
    :meth:`spin` spins until the next tick: this rclpy's EventsExecutor does not return at
    ``timeout_sec`` while events keep coming, and a composed lockstep loop always has one (a
    signal was never looked at)."""

    def __init__(self, node: Any, period_s: float) -> None:
        self.node, self.period_s, self.future = node, period_s, Future()
        self.timer = node.create_timer(period_s, self._tick, clock=steady_clock())

    def _tick(self) -> None:
        if not self.future.done():
            self.future.set_result(True)

    def spin(self, executor: Any) -> None:
        self.future = Future()
        executor.spin_until_future_complete(self.future, timeout_sec=self.period_s)


def spin_hosted(executor: Any, hosted: Sequence[Hosted], stop: StopSignals,
                ticker: Ticker) -> Hosted | None:
    """Spin until a node fails (returned), every loop node ended, or a signal came; looks at
    every tick of ``ticker``."""
    loops = [h for h in hosted if h.loop]

    def failed() -> Hosted | None:
        for h in hosted:
            h.report()
        return next((h for h in hosted if (h.code() or 0) != 0), None)
    while rclpy.ok() and not stop:
        if failed() is not None or (loops and all(h.code() is not None for h in loops)):
            break
        ticker.spin(executor)
    return failed()


def drain(executor: Any, recorder: Any, ticker: Ticker, quiet_s: float = DRAIN_QUIET_S,
          limit_s: float = DRAIN_LIMIT_S) -> None:
    """Spin on until ``recorder`` has written nothing but /diagnostics (the nodes' timers go on)
    for ``quiet_s``, counted from its last write
    (:meth:`hydro_ftc.bag.writer.BagWriter.last_write_s`) and looked at after each spin - the
    first takes what is waiting - at most ``limit_s``: the
    messages the loop nodes' writers had acknowledged reach the bag before it is closed (its
    close writes what is still queued). (The loop nodes stay on the executor: a host that
    removed them once hung after its exit line, before its teardown began.)"""
    deadline = time.monotonic() + limit_s
    while rclpy.ok() and time.monotonic() < deadline:
        ticker.spin(executor)
        if time.monotonic() - recorder.bag.last_write_s(DIAGNOSTICS) >= quiet_s:
            return


@contextmanager
def rclpy_process(argv: list[str] | None, nodes: list, restore: bool = False
                  ) -> Iterator[StopSignals]:
    """rclpy initialised without its signal handlers (SIGINT/SIGTERM/SIGHUP only set the
    yielded :class:`~hydro_ftc.ros.spin.StopSignals`, never KeyboardInterrupt), then ``nodes``
    (filled by the caller) destroyed and rclpy shut down (:func:`~hydro_ftc.ros.spin.teardown`)
    and the signals ignored - or, ``restore``, their handlers from before put back (a process
    that goes on: ``hydro-ftc run``'s launcher, the live CLI). :func:`host` runs in it; so do
    the bag player, which publishes without spinning, and those two."""
    stop = init(args=argv)
    try:
        yield stop
    finally:
        teardown(nodes, None if restore else stop)  # within TEARDOWN_LIMIT_S, else exit 1
        if restore:
            stop.restore()


def host(names: Sequence[str], argv: list[str], label: str | None = None,
         classes: dict[str, Any] | None = None) -> int:
    """Run the nodes ``names`` (of :data:`HOSTABLE`, or of ``classes``: {name: node class},
    built from its validated values when ``name`` has parameters (``params.NODE_GROUPS``),
    else called without arguments: the monitor, the plot bridge) in this process; the exit
    code (see the module docstring). A node of ``classes`` that is not the recorder ends when
    its ``stop`` future completes (an observer's never does: it runs until a signal)."""
    classes = classes or {}
    label = label or '+'.join(names)
    confine_current_process()  # DDS on loopback + shared memory, however the nodes are started
    values = {n: startup_or_exit(n, argv) for n in names if n in NODE_GROUPS}
    latency_request = realtime_setup(values, label)
    if 'recorder' in names:
        from .recorder_node import SWITCH_INTERVAL_S
        sys.setswitchinterval(SWITCH_INTERVAL_S)
    hosted: list[Hosted] = []
    nodes: list = []
    code = 0
    with rclpy_process(argv, nodes) as stop:
        try:
            code = _run(names, values, classes, hosted, nodes, stop)
        except ExternalShutdownException:
            code = 0
        finally:
            for h in hosted:
                h.close()
                if not h.loop and h.node.fatal is not None:
                    code = code or (h.code() or 0)
    if latency_request is not None:
        latency_request.close()
    return code


def intra_process_bus(values: dict) -> IntraProcessBus | None:
    """The host's intra-process bus (:mod:`hydro_ftc.core.intra_process`) when it hosts more
    than one loop node and none of them has ``use_intra_process_comms`` false; else None."""
    loop = [v for n, v in values.items() if n in LOOP_NODES]
    if len(loop) < 2 or not all(v.get('use_intra_process_comms', True) for v in loop):
        return None
    return IntraProcessBus()


def _run(names: Sequence[str], values: dict, classes: dict, hosted: list[Hosted], nodes: list,
         stop: StopSignals) -> int:
    """:func:`host`'s nodes built, spun, stopped and drained; the exit code."""
    bus = intra_process_bus(values)
    for name in names:  # the recorder first when hosted: it sees the others' endpoints
        cls = classes.get(name) or _node_class(name)
        if name not in values:
            node = cls()
        elif bus is not None and name in LOOP_NODES:
            node = cls(values[name], intra=bus)
        else:
            node = cls(values[name])
        node.stop_signals = stop  # a node may ask whether it is being stopped (plant)
        hosted.append(Hosted(name, node))
        nodes.append(node)
    quiet_garbage_collector()
    ticker = Ticker(hosted[0].node, SIGNAL_POLL_S)
    executor = make_executor()
    if bus is not None:  # a task is queued behind the events already waiting (a re-armed
        # timer runs first and starved the subscriptions: docs/notes.md section 4)
        bus.schedule = lambda: executor.create_task(bus.drain)
    for h in hosted:
        executor.add_node(h.node)
    failed = spin_hosted(executor, hosted, stop, ticker)
    why = (stop.describe() if stop else
           f'the failure of {failed.name}' if failed is not None else None)
    if why is not None:
        for h in hosted:
            h.stop_early(why, executor, ticker)
    for h in hosted:
        if not h.loop and rclpy.ok():
            drain(executor, h.node, ticker)
    for h in hosted:
        h.report()
    return (failed.code() or 0) if failed is not None else 0


def run_node(node_cls: Any, node_name: str, args: list[str] | None = None) -> int:
    """The ``main`` of one node's executable: :func:`host` of ``node_cls`` alone (the
    recorder: ``node_cls`` None)."""
    classes = {node_name: node_cls} if node_cls is not None else None
    return host([node_name], list(sys.argv if args is None else args), label=node_name,
                classes=classes)


def parse_nodes(text: str) -> list[str]:
    """``--nodes`` of the ``graph`` executable: names of :data:`HOSTABLE`, comma-separated,
    in start order (ValueError naming the item and the allowed names)."""
    names = [s.strip() for s in text.split(',') if s.strip()]
    for n in names:
        if n not in HOSTABLE:
            raise ValueError(f'--nodes item {n!r}: expected one of {", ".join(HOSTABLE)}')
    if not names or len(set(names)) != len(names):
        raise ValueError(f'--nodes {text!r}: expected distinct names of {", ".join(HOSTABLE)}')
    # the recorder first (it must see the others' endpoints), the plant last (it waits)
    return sorted(names, key=lambda n: ('recorder', 'controller', 'detector', 'plant').index(n))


DEFAULT_NODES = 'plant,controller,detector'


def main(args: list[str] | None = None) -> None:
    """Console script ``graph``: ``graph [--nodes plant,controller,detector[,recorder]]
    [--ros-args ...]`` - the nodes composed in one process."""
    argv = list(sys.argv if args is None else args)
    split = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    ap = argparse.ArgumentParser(prog='graph', description=(
        'the hydro_ftc nodes composed in one process on one executor (each keeps its name, '
        'parameters, topics and services)'))
    ap.add_argument('--nodes', default=DEFAULT_NODES,
                    help=f'comma-separated subset of {",".join(HOSTABLE)} (default '
                         f'{DEFAULT_NODES})')
    opts, _ = ap.parse_known_args(argv[1:split])
    try:
        names = parse_nodes(opts.nodes)
    except ValueError as exc:
        ap.error(str(exc))
    raise SystemExit(host(names, argv, label='graph'))


if __name__ == '__main__':
    main()
