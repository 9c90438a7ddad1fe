"""Helpers of the node-graph tests: short scenario files, a probe node, running the graph.

The set-up every graph test shares lives here once: :func:`run_graph` (the one start/stop of a
graph - ``hydro-ftc run`` or hand-started nodes, ending by itself, by a kill or a SIGINT - and
what it must have ended with), :func:`wait_for` (poll a condition against hangs only),
:func:`node_args` (the ``--ros-args`` of a hand-started node), :class:`Nodes` (hand-started
node processes, stopped at the end whatever happened: SIGINT, then SIGTERM, then SIGKILL as the
last resort - hydro_ftc.app.supervisor.stop_processes), :func:`set_parameter` (a ``ros2 param
set`` once the run has reached a sample) and the ``probe`` fixture (a :class:`Probe` closed
after the test; conftest.py makes it available to every test file).
"""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from hydro_ftc.app.supervisor import stop_processes
from hydro_ftc.core import topics
from hydro_ftc.core.params import defaults_file
from hydro_ftc.graph_env import allocate_domain, apply_to_current_process

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / 'config' / 'scenarios'
HANG_TIMEOUT_S = 300.0  # against hangs only; never asserted as a performance limit
AFTER_DONE_S = 20.0  # Probe.wait_done: how long rows may still come after run_status 'done'
GRAPH_NODES = ('controller', 'detector', 'plant')  # the start order of the hand-started tests

SAMPLE_TOPICS = {
    topics.STATE: topics.STATE_FIELDS,
    topics.COMMAND: topics.COMMAND_FIELDS,
    topics.CONTROLLER_STATUS: topics.CONTROLLER_STATUS_FIELDS,
    topics.DETECTOR_STATUS: topics.DETECTOR_STATUS_FIELDS,
    topics.PLANT_TRUTH: topics.PLANT_TRUTH_FIELDS,
}


def wait_for(cond, timeout=HANG_TIMEOUT_S, poll_s=0.02):
    """Poll ``cond()`` every ``poll_s`` until it is true (True) or ``timeout`` s passed (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(poll_s)
    return False


def write_scenario(path, base, overrides):
    """A scenario file: ``base`` (a file name in config/scenarios, or an absolute path) with
    flat ``overrides``."""
    doc = yaml.safe_load((SCENARIOS / base).read_text()) if base else {
        '/**': {'ros__parameters': {}}}
    params = doc['/**']['ros__parameters']
    for key, value in overrides.items():
        group, name = key.split('.', 1)
        params.setdefault(group, {})[name] = value
    Path(path).write_text(yaml.safe_dump(doc))
    return Path(path)


class Done:
    """The outcome of :meth:`Probe.wait_done`: true or false, and what was missing."""

    def __init__(self, ok, why):
        self.ok, self.why = ok, why

    def __bool__(self):
        return self.ok

    def __repr__(self):
        return 'done' if self.ok else f'not done {self.why}'


class Probe:
    """An rclpy node 'probe' recording every per-sample topic (observer QoS, depth 1000).

    ``rows[topic]`` holds one tuple per sample, whether the topic is 1-row or batched.

    It owns the default rclpy context, initialised on a domain id of its own (``self.env`` is
    the environment for the graph it observes), so one run never sees another's messages.
    """

    def __init__(self, name='probe', domain_id=None, sample_topics=None, residuals=True):
        apply_to_current_process()
        import rclpy
        from std_msgs.msg import Bool, Float64, Float64MultiArray, String
        from rclpy.task import Future

        from hydro_ftc.ros import qos
        from hydro_ftc.core.topics import RUN_STATUS
        from hydro_ftc.core.topics import parse_run_status
        from hydro_ftc.ros.messages import rows
        from hydro_ftc.ros.spin import spin

        self.rclpy = rclpy
        # a domain reserved on this machine for the probe's graph (hydro_ftc.graph_env lease:
        # locked ids, the session's and busy ports are skipped), released in close()
        self.lease = allocate_domain() if domain_id is None else None
        self.domain_id = self.lease.domain_id if self.lease is not None else domain_id
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id))
        rclpy.init(domain_id=self.domain_id)
        self.node = rclpy.create_node(name)
        # sample_topics: the per-sample topics to take (default all five); a probe that takes
        # fewer (and no residuals) costs the shared cores less in a realtime run
        self.rows = {t: [] for t in (sample_topics or SAMPLE_TOPICS)}
        self.status = []
        self._parse = parse_run_status
        self._rows = rows
        self.lock = threading.Lock()
        for topic in self.rows:
            self.node.create_subscription(Float64MultiArray, topic,
                                          self._make_cb(topic), qos.OBSERVER_SUB)
        self.node.create_subscription(String, RUN_STATUS, self._on_status, qos.LATCHED)
        self.flags = []
        self.residuals = []
        self.node.create_subscription(Bool, topics.FAULT_FLAG,
                                      lambda m: self.flags.append(m.data), qos.LATCHED)
        if residuals:
            self.node.create_subscription(Float64, topics.RESIDUAL,
                                          lambda m: self.residuals.append(m.data),
                                          qos.OBSERVER_SUB)
        self.stop = Future()
        self.thread = threading.Thread(target=spin, args=(self.node,),
                                       kwargs={'stop_future': self.stop}, daemon=True)
        self.thread.start()

    def _make_cb(self, topic):
        out = self.rows[topic]
        fields = SAMPLE_TOPICS[topic]
        unpack = self._rows

        def cb(msg):  # 1-row or batched layout: one row per sample either way
            out.extend(unpack(msg, fields)[1])
        return cb

    def _on_status(self, msg):
        self.status.append(self._parse(msg.data))

    def clear(self):
        for rows in self.rows.values():
            rows.clear()
        self.status.clear()
        self.flags.clear()
        self.residuals.clear()

    def latest_sample(self, topic=topics.STATE):
        rows = self.rows[topic]
        return int(rows[-1][0]) if rows else -1

    def wait_done(self, n, timeout=HANG_TIMEOUT_S, after_done_s=AFTER_DONE_S):
        """Wait until run_status is done and every per-sample topic has ``n`` rows; a
        :class:`Done` (false, with what was missing in its repr, if the wait timed out).

        Once 'done' was seen, at most ``after_done_s`` more: the callers wait for the
        launcher first, so the graph's writers are gone and a row missing by then never comes
        (a tail loss used to cost the whole ``timeout``, 300 s, per failed run)."""
        deadline = time.monotonic() + timeout
        done_deadline = None
        while time.monotonic() < min(deadline, done_deadline or deadline):
            done = any(s.get('state') == 'done' for s in self.status)
            if done and all(len(r) >= n for r in self.rows.values()):
                return Done(True, '')
            if done and done_deadline is None:
                done_deadline = time.monotonic() + after_done_s
            time.sleep(0.05)
        rows = {t: (len(r), max((int(x[0]) for x in r), default=None))
                for t, r in self.rows.items()}
        states = [s.get('state') for s in self.status]
        waited = (f'after {timeout:g} s' if done_deadline is None
                  else f"{after_done_s:g} s after run status 'done'")
        return Done(False, f'{waited}: run states {states}, rows (count, last sample) of {n} '
                           f'wanted: {rows}; (rows, first, last, first missing sample): '
                           f'{self.coverage()}')

    def coverage(self):
        """``{topic: (rows, first, last, first missing sample)}`` of what the probe received
        (:func:`sample_coverage`), for failure messages."""
        with self.lock:
            return {t: sample_coverage([x[0] for x in r]) for t, r in self.rows.items()}

    def trace(self):
        """``{topic: {field: array ordered by sample}}`` (asserts no gap, no duplicate)."""
        out = {}
        for topic in self.rows:
            fields = SAMPLE_TOPICS[topic]
            arr = np.array(self.rows[topic], dtype=float)
            samples = arr[:, 0].astype(int)
            assert np.array_equal(samples, np.arange(len(samples))), (
                f"{topic}: gap or reorder: {len(samples)} rows, first {samples[:5]}, "
                f"bad at {np.flatnonzero(samples != np.arange(len(samples)))[:5]}, "
                f"last {samples[-5:]}")
            out[topic] = {f: arr[:, i] for i, f in enumerate(fields)}
        return out

    def close(self):
        self.stop.set_result(None)
        self.thread.join(timeout=10.0)
        self.node.destroy_node()
        self.rclpy.try_shutdown()
        if self.lease is not None:
            self.lease.release()


LAYOUTS = ('separate', 'composed', 'composed-intra-off')
"""How ``hydro-ftc run`` places the nodes: one process each (``--no-compose``) or all in one
(``--compose``; ``composed-intra-off``: with ``--no-intra-process-comms``, every message
through DDS); the ``layout`` fixture (conftest.py) runs a test with each."""
LAYOUT_ARGS = {'separate': ['--no-compose'], 'composed': ['--compose'],
               'composed-intra-off': ['--compose', '--no-intra-process-comms'],
               'composed-loop': ['--compose-loop'],
               'composed-loop-intra-off': ['--compose-loop', '--no-intra-process-comms']}
"""``hydro-ftc run``'s arguments of each layout."""
COMPOSED = ('composed', 'composed-intra-off')
"""The layouts that put every node in one process."""


def launch(scenario_file, out_dir, *extra, observers='probe', env=None, record=False,
           layout=None):
    """Start ``hydro-ftc run`` (as ``python -m hydro_ftc.app.run``) in ``env``'s domain;
    ``layout`` one of :data:`LAYOUTS` or ``composed-loop`` (the recorder apart; None: the
    run's default for its mode)."""
    env = dict(os.environ if env is None else env)
    cmd = [sys.executable, '-m', 'hydro_ftc.app.run', str(scenario_file), '--out', str(out_dir),
           '--quiet', *extra] + ([] if record else ['--no-record'])
    if layout is not None:
        cmd += LAYOUT_ARGS[layout]
    if observers:
        cmd += ['--observers', observers]
    return subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


class GraphRun:
    """A graph :func:`run_graph` started, as its ``during(graph)`` sees it: ``probe``,
    ``scenario`` (and ``scenario_file``), ``out`` (the run directory), ``proc`` (the
    ``hydro-ftc run`` launcher; None for a hand-started graph) or ``procs`` (``{name:
    process}`` of the hand-started node processes, the latest under each name; composed: one,
    ``graph``) and ``nodes`` (their :class:`Nodes`, to start another)."""

    def __init__(self, probe, scenario, scenario_file, out, layout, record):
        self.probe, self.scenario, self.scenario_file, self.out = (probe, scenario,
                                                                   scenario_file, out)
        self.layout, self.record = layout, record
        self.proc = None
        self.nodes = None
        self.pids = {}       # {name: pid} of the node processes, taken before a kill / SIGINT
        self.stopped_at = None  # time.monotonic() of the kill or the first SIGINT

    @property
    def procs(self):
        return self.nodes.procs if self.proc is None else {}

    def ended(self):
        """The launcher (hand-started: the plant, or the composed process) has exited."""
        if self.proc is not None:
            return self.proc.poll() is not None
        return self.procs.get('plant', self.procs.get('graph')).poll() is not None

    def wait_sample(self, n):
        """Wait until the probe saw state sample ``n`` or the graph ended (then True: what a
        test checks after a run that ended early is its own); asserts against a hang."""
        assert wait_for(lambda: self.probe.latest_sample() >= n or self.ended(), poll_s=0.002), \
            f'the run did not reach sample {n}: the probe saw {self.probe.latest_sample()}'

    def node_pids(self):
        """``{name: pid}`` of the node processes (``graph``: the composed one), once every one
        expected is there: the launcher's children, or the hand-started processes."""
        if self.proc is None:
            return {name: p.pid for name, p in self.procs.items() if p.poll() is None}
        names = {'plant', 'controller', 'detector'} | ({'recorder'} if self.record else set())
        want = {'separate': names, 'composed': {'graph'}, 'composed-intra-off': {'graph'},
                'composed-loop': {'graph'} | (names & {'recorder'})}.get(self.layout)

        def found():
            c = launcher_children(self.proc.pid)
            return c if (set(c) >= want if want is not None
                         else 'graph' in c or set(c) >= names) else None
        pids = wait_for(found, HANG_TIMEOUT_S) and found()
        assert pids, f'nodes did not start: {launcher_children(self.proc.pid)}'
        return pids

    def kill(self, name):
        """SIGKILL node process ``name`` (``graph``: the composed one) or the ``launcher``."""
        if self.proc is not None:
            self.pids = self.node_pids()
        self.stopped_at = time.monotonic()
        os.kill(self.proc.pid if name == 'launcher' else
                (self.pids or self.node_pids())[name], signal.SIGKILL)

    def interrupt(self, whom, rounds=1):
        """SIGINT ``whom`` - ``launcher`` (a Ctrl-C of ``hydro-ftc run`` alone) or ``graph``
        (every process of the graph still running: the launcher and each node process, as a
        terminal's Ctrl-C reaches the whole group) - ``rounds`` times 20 ms apart (2: the
        terminal's, then ``ros2 launch``'s own)."""
        self.pids = self.node_pids()
        if whom == 'launcher':
            pids = [self.proc.pid]
        else:
            pids = ([] if self.proc is None else [self.proc.pid]) + list(self.pids.values())
        self.stopped_at = time.monotonic()
        for _ in range(rounds):
            for pid in pids:
                try:
                    os.kill(pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
            time.sleep(0.02)


class Finished:
    """What :func:`run_graph` returns: ``scenario``, ``trace`` (the probe's, or None), ``run``
    (run.json; None for a hand-started graph or without one), ``code`` (the launcher's exit
    code; hand-started: the plant's or the composed process's), ``codes`` and ``outputs``
    (hand-started: ``{name: exit code}`` / ``{name: stdout + stderr}`` of each process;
    codes only of those that ended by the run's end or its SIGINT), ``err`` (the launcher's
    stderr), ``out`` (the run directory), ``pids`` (``{name: pid}`` before a kill or SIGINT)
    and ``exit_after_s`` (from the kill or first SIGINT to the launcher's exit). It unpacks as
    ``(scenario, trace, run)``."""

    def __init__(self, graph, **fields):
        self.scenario, self.out, self.pids = graph.scenario, graph.out, graph.pids
        self.trace = self.run = self.err = self.exit_after_s = None
        self.codes, self.outputs = {}, {}
        self.__dict__.update(fields)

    def __iter__(self):
        return iter((self.scenario, self.trace, self.run))


def run_graph(tmp_path, base, overrides, tag, *extra, probe, layout=None, record=False,
              observers='probe', hand_started=False, mode='realtime', continuous=None,
              after_sample=None, during=None, kill=None, interrupt=None, sigints=1,
              expect_code=0, samples=None, start=None):
    """The graph tests' one run: ``base`` (a scenario in config/scenarios) with flat
    ``overrides`` (written to ``tmp_path / f'{tag}.yaml'``), started in the domain of ``probe``
    (the test's ``probe`` fixture; cleared first) as ``hydro-ftc run`` (``extra``: its
    arguments; ``layout`` one of :data:`LAYOUTS` or ``composed-loop``, ``record``,
    ``observers``; the run's directory ``tmp_path / f'run_{tag}'``) or, ``hand_started``, as
    ``ros2 run`` starts the nodes (:meth:`Nodes.start_graph`, :func:`node_args` with
    ``mode``, ``continuous`` and ``extra``; ``layout`` separate or composed; or ``start(nodes)``
    starts them, given a :class:`Nodes`).

    Then, in this order and each only if given: wait until the probe saw sample
    ``after_sample`` (or the graph ended); ``during(graph)`` (a :class:`GraphRun`: a live
    parameter set, an injection, a stall); ``kill`` (SIGKILL of that node process, ``graph``
    or the ``launcher``); ``interrupt`` (``launcher`` or ``graph``, ``sigints`` rounds:
    :meth:`GraphRun.interrupt`). The run then ends by itself or by that, and run_graph asserts
    that the launcher (hand-started: the plant or the composed process, or after ``interrupt``
    every process it reached) exited ``expect_code``, and for a ``hydro-ftc run``: run.json's
    domain id is the probe's and the layout is the one asked for. A ``hydro-ftc run`` that ended
    by itself with exit 0 or 3 (contaminated) also had every node exit 0 and the probe received
    ``samples`` rows of each topic: default every sample of the scenario (the probe's trace is
    returned), an int or ``samples(run.json)`` (a realtime run skips samples; no trace); a
    hand-started graph waits for ``samples`` only if given. Whatever failed, every process
    still running is stopped (SIGINT first). Returns a :class:`Finished`."""
    import json
    from hydro_ftc.core.params import load_scenario
    scen_file = write_scenario(tmp_path / f'{tag}.yaml', base, overrides)
    graph = GraphRun(probe, load_scenario(scen_file), scen_file, tmp_path / f'run_{tag}',
                     layout, record)
    probe.clear()
    with Nodes(probe.env) as nodes:
        graph.nodes = nodes
        if hand_started and start is not None:
            start(nodes)
        elif hand_started:
            nodes.start_graph(*node_args(scen_file, *extra, mode=mode, continuous=continuous),
                              layout=layout or 'separate')
        else:
            graph.proc = launch(scen_file, graph.out, *extra, observers=observers,
                                env=probe.env, record=record, layout=layout)
        try:
            if after_sample is not None:
                graph.wait_sample(after_sample)
            if during is not None:
                during(graph)
            if kill is not None:
                graph.kill(kill)
            if interrupt is not None:
                graph.interrupt(interrupt, sigints)
            if graph.proc is None:
                return _hand_started_end(graph, nodes, interrupt, expect_code, samples)
            code, _, err = finish(graph.proc)
        except BaseException:
            if graph.proc is not None and graph.proc.poll() is None:
                stop_processes([graph.proc], group=False)  # SIGINT first: it stops its graph
            raise
    exit_after_s = (None if graph.stopped_at is None
                    else time.monotonic() - graph.stopped_at)
    assert code == expect_code, f'launcher exit {code}, wanted {expect_code}\n{err}'
    path = graph.out / 'run.json'
    run = json.loads(path.read_text()) if path.exists() else None
    trace = None
    if run is not None:
        assert run['domain_id'] == probe.domain_id, \
            f"run.json's domain {run['domain_id']}, the probe's {probe.domain_id}"
        if layout is not None:
            assert run['composed'] is (layout in COMPOSED), \
                f"run.json's layout: composed {run['composed']}, asked for {layout}"
    if kill is None and interrupt is None and expect_code in (0, 3):
        assert run is not None, f'no run.json in {graph.out}\n{err}'
        want = graph.scenario.n_samples if samples is None else (
            samples(run) if callable(samples) else samples)
        done = probe.wait_done(want)
        assert done, f'probe did not receive every sample: {done.why}'
        assert set(run['exit_codes'].values()) == {0}, run['exit_codes']
        trace = probe.trace() if samples is None else None
    return Finished(graph, trace=trace, run=run, code=code, err=err,
                    exit_after_s=exit_after_s)


def _hand_started_end(graph, nodes, interrupt, expect_code, samples):
    """run_graph's end of a hand-started graph: the processes interrupted (else the plant or
    the composed process) exit ``expect_code``; the rest is stopped."""
    if interrupt is not None:
        ending = {n: p for n, p in graph.procs.items() if p.pid in graph.pids.values()}
    else:
        ending = {n: p for n, p in graph.procs.items() if n in ('plant', 'graph')}
    outputs, codes = {}, {}
    for name, p in ending.items():
        outputs[name], _ = p.communicate(timeout=60 if interrupt else HANG_TIMEOUT_S)
        codes[name] = p.returncode
    for name, code in codes.items():
        assert code == expect_code, f'{name} exit {code}, wanted {expect_code}:\n{outputs[name]}'
    if samples is not None:
        done = graph.probe.wait_done(samples)
        assert done, f'probe did not receive every sample: {done.why}'
    nodes.stop_all()
    for name, p in graph.procs.items():
        if name not in outputs:
            outputs[name], _ = p.communicate(timeout=60)
    code = codes.get('plant', codes.get('graph'))
    return Finished(graph, code=code, codes=codes, outputs=outputs)


def finish(proc, timeout=HANG_TIMEOUT_S):
    """Wait for the launcher; return (returncode, stdout, stderr)."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        stop_processes([proc], group=False)  # SIGINT first: the launcher stops its graph
        out, err = proc.communicate()
        raise AssertionError(f'launcher hung\n{err}') from None
    return proc.returncode, out, err


def start_node(name, *ros_args, env=None):
    """Start one node process (own session) with ``--ros-args *ros_args``."""
    return subprocess.Popen([sys.executable, '-m', f'hydro_ftc.ros.{name}_node', '--ros-args',
                             *ros_args], env=dict(os.environ if env is None else env), cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def node_pid(name, out_dir):
    """The pid of the process hosting node ``name`` of the ``hydro-ftc run`` writing to
    ``out_dir`` (its own, or the composed one)."""
    found = subprocess.run(['pgrep', '-f', f'hydro_ftc.ros.{name}_node.*{out_dir}'],
                           capture_output=True, text=True).stdout.split()
    if not found:
        found = subprocess.run(['pgrep', '-f', f'hydro_ftc.ros.host .*{name}.*{out_dir}'],
                               capture_output=True, text=True).stdout.split()
    return int(found[0])


def launcher_children(ppid):
    """``{node name: pid}`` of the ``hydro_ftc.ros.<x>_node`` children of ``ppid`` (``graph``:
    the ``hydro_ftc.ros.host`` hosting the composed nodes)."""
    out = {}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat') as f:
                fields = f.read().rsplit(')', 1)[1].split()
            if int(fields[1]) != ppid:
                continue
            cmd = Path(f'/proc/{entry}/cmdline').read_bytes().split(b'\0')
        except (OSError, ValueError, IndexError):
            continue
        for arg in cmd:
            text = arg.decode(errors='replace')
            if text.startswith('hydro_ftc.ros.') and text.endswith('_node'):
                out[text[len('hydro_ftc.ros.'):-len('_node')]] = int(entry)
            elif text == 'hydro_ftc.ros.host':
                out['graph'] = int(entry)
    return out


def stop_for(pid, seconds):
    """SIGSTOP ``pid`` for ``seconds``, then SIGCONT: a stalled peer."""
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        os.kill(pid, signal.SIGCONT)


class CompetingLoad:
    """``n`` busy Python processes (``while 1: pass``) competing for the cores while the block
    runs: a loaded host. The stall tests must hold with it (issue 14)."""

    def __init__(self, n=2):
        self.n = n
        self.procs = []

    def __enter__(self):
        self.procs = [subprocess.Popen([sys.executable, '-c', 'while 1: pass'])
                      for _ in range(self.n)]
        return self

    def __exit__(self, *exc):
        self.release()

    def release(self):
        """End the load now (the block may go on unloaded); idempotent."""
        for p in self.procs:
            p.kill()
            p.wait()


def node_args(scenario_file, *extra, mode='realtime', continuous=None):
    """``--ros-args`` of a hand-started node (as ``ros2 run hydro_ftc NODE --ros-args ...``):
    the shipped defaults and ``scenario_file`` as parameter files, ``mode``, ``continuous``
    (None: the node's default, true) and ``extra``. Realtime nodes get no SCHED_FIFO and no CPU
    latency request (``rt_priority:=0``, ``rt_cpu_latency_us:=-1``): the tests share the host."""
    args = ['--params-file', str(defaults_file()), '--params-file', str(scenario_file),
            '-p', f'mode:={mode}']
    if continuous is not None:
        args += ['-p', f'continuous:={"true" if continuous else "false"}']
    if mode == 'realtime':
        args += ['-p', 'rt_priority:=0', '-p', 'rt_cpu_latency_us:=-1']
    return args + list(extra)


class Nodes:
    """Hand-started node processes (:func:`start_node`, each in its own session) in ``env``'s
    domain; a context manager that, on leaving, stops every process still running, whatever
    the test did (:func:`hydro_ftc.app.supervisor.stop_processes`: SIGINT + SIGCONT - a test
    may have stopped one - then SIGTERM, SIGKILL only as the last resort: a SIGKILLed
    participant leaves its Fast DDS shared memory behind).

    ``nodes[name]`` is the latest process started under ``name``.
    """

    def __init__(self, env):
        self.env = env
        self.procs = {}
        self._started = []

    def add(self, name, proc):
        """Look after ``proc``, a process started otherwise (e.g. a recorder); returns it."""
        self.procs[name] = proc
        self._started.append(proc)
        return proc

    def start(self, name, *ros_args):
        """Start node ``name`` with ``--ros-args *ros_args``; returns the process."""
        return self.add(name, start_node(name, *ros_args, env=self.env))

    def start_graph(self, *ros_args, names=GRAPH_NODES, layout='separate'):
        """Start ``names`` (controller, detector, plant) with the same ``ros_args``, each as
        ``ros2 run hydro_ftc NAME`` (``layout`` separate) or all in one process as ``ros2 run
        hydro_ftc graph --nodes ...`` (composed: under the name ``graph``; composed-intra-off:
        with ``-p use_intra_process_comms:=false``); returns ``{name: process}`` of those
        started."""
        if layout in COMPOSED:
            off = ['-p', 'use_intra_process_comms:=false'] if layout != 'composed' else []
            proc = subprocess.Popen(
                [sys.executable, '-m', 'hydro_ftc.ros.host', '--nodes', ','.join(names),
                 '--ros-args', *ros_args, *off], env=dict(self.env), cwd=ROOT,
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                start_new_session=True)
            return {'graph': self.add('graph', proc)}
        return {name: self.start(name, *ros_args) for name in names}

    def __getitem__(self, name):
        return self.procs[name]

    def stop_all(self):
        """Stop every process still running (together); returns the signals needed."""
        return stop_processes(self._started)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop_all()


def set_parameter(probe, node, name, value, after_sample=0, timeout=HANG_TIMEOUT_S):
    """``ros2 param set /NODE NAME VALUE`` from ``probe`` once the probe has seen a state past
    ``after_sample``; asserts the set succeeded and returns the parameter client."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(probe.node, node)
    assert client.wait_for_services(timeout_sec=120.0), f'no parameter services on {node}'
    assert wait_for(lambda: probe.latest_sample() >= after_sample, timeout, 0.01), \
        f'the run did not reach sample {after_sample}'
    sent_at = probe.latest_sample()
    future = client.set_parameters([Parameter(name, value=value)])
    answered = wait_for(future.done, 60.0, 0.01)
    # the probe decodes every per-sample topic in Python and can lag the graph by seconds on a
    # loaded host: a set sent after the run ended is never answered - say so
    ended = any(s.get('state') == 'done' for s in probe.status)
    assert answered, (f'{node}: set {name} not answered in 60 s (sent when the probe had seen '
                      f'sample {sent_at}; run_status done seen by the probe: {ended})')
    result = future.result().results[0]
    assert result.successful, result.reason
    return client


@pytest.fixture
def probe(request):
    """A :class:`Probe` in a domain of its own, closed after the test; a test (or module)
    marked ``@pytest.mark.probe(cls=C, **kwargs)`` gets ``C(**kwargs)`` (a Probe subclass, a
    name, fewer topics; ``cls`` by keyword: a mark given one class decorates it)."""
    mark = request.node.get_closest_marker('probe')
    kwargs = dict(mark.kwargs) if mark is not None else {}
    p = kwargs.pop('cls', Probe)(**kwargs)
    yield p
    p.close()


def sample_coverage(samples):
    """``(rows, first, last, first missing)`` of the sample numbers a topic delivered
    (first missing: the first sample of ``first..last`` not there, None if none is)."""
    ks = sorted({int(k) for k in samples})
    if not ks:
        return (0, None, None, None)
    missing = next((a + 1 for a, b in zip(ks, ks[1:]) if b != a + 1), None)
    return (len(samples), ks[0], ks[-1], missing)


def longest_episode(samples, flagged):
    """``(first, last, rows)`` of the longest run of ``flagged`` rows among the rows a lossy
    subscriber received, in sample order: the span ``last - first + 1`` counts the samples of
    the episode whether or not the subscriber got each one (a best-effort probe on a loaded
    host drops ~40 % of a realtime run's states, so a count of flagged rows is not the
    episode's length); ``(None, None, 0)`` if no row is flagged."""
    order = np.argsort(samples, kind='stable')
    k, f = np.asarray(samples)[order], np.asarray(flagged, dtype=bool)[order]
    best, start = (None, None, 0), None
    for i, on in enumerate(np.append(f, False)):
        if on and start is None:
            start = i
        elif not on and start is not None:
            first, last = k[start], k[i - 1]
            if best[0] is None or last - first > best[1] - best[0]:
                best = (first, last, i - start)
            start = None
    return best


def bag_coverage(bag_dir):
    """``{topic: sample_coverage}`` of the per-sample topics recorded in ``bag_dir``."""
    from hydro_ftc.bag.cdr import decode_rows
    from hydro_ftc.bag.reader import read_messages
    seen = {t: [] for t in SAMPLE_TOPICS}
    for msg in read_messages(str(bag_dir), topics=list(SAMPLE_TOPICS)):
        _, data = decode_rows(msg.data, SAMPLE_TOPICS[msg.topic])
        seen[msg.topic].extend(data[:, 0])
    return {t: sample_coverage(s) for t, s in seen.items()}


RUN_REPORT_KEYS = ('final_status', 'ok', 'completed', 'contaminated', 'interrupted', 'n_samples',
                   'failure', 'launcher_error', 'exit_codes', 'warnings', 'traffic',
                   'plant_summary', 'node_summaries')


def run_report(out_dir, log_lines=20):
    """What a ``hydro-ftc run`` directory says about the run, for a failure message: run.json's
    outcome and every node's diagnostics summary, per recorded topic (rows, first, last sample,
    first missing sample) and the end of each log."""
    import json
    out_dir = Path(out_dir)
    parts = [f'run directory {out_dir}']
    try:
        run = json.loads((out_dir / 'run.json').read_text())
    except (OSError, ValueError) as exc:
        parts.append(f'run.json: {exc}')
    else:
        parts += [f'run.json {key}: {json.dumps(run[key], default=str, sort_keys=True)}'
                  for key in RUN_REPORT_KEYS if key in run]
    bag = out_dir / 'bag'
    if bag.is_dir():
        try:
            cover = bag_coverage(bag)
        except Exception as exc:  # noqa: BLE001 - a report, whatever the bag's state
            parts.append(f'bag: unreadable ({exc!r})')
        else:
            parts += [f'bag {t}: rows {c[0]}, samples {c[1]}..{c[2]}, first missing {c[3]}'
                      for t, c in cover.items()]
    else:
        parts.append('bag: none')
    logs = sorted((out_dir / 'logs').glob('*.log')) + sorted(out_dir.parent.glob(
        out_dir.name + '*.log'))
    for log in logs:
        try:
            tail = log.read_text(errors='replace').splitlines()[-log_lines:]
        except OSError:
            continue
        parts.append(f'--- {log.name} (last {len(tail)} lines)')
        parts += [f'  | {line}' for line in tail]
    return '\n'.join(parts)
