"""``hydro-ftc run``: run a scenario through the real node graph (no ros2 launch needed).

    hydro-ftc run SCENARIO.yaml [--mode lockstep|realtime] [--controller nrc|ftc] [--out DIR]
                                [--no-record] [--set KEY=VALUE ...] [--observers NAMES]
                                [--cpus auto|off|NAME=CPU[+CPU],...]

1. ``load_scenario`` validates the scenario (+ ``--set``/``--controller``); an error is printed
   with file, key, value and range and the exit status is 2.
2. ``DIR/params.yaml``: the effective SPECS parameters (``/**`` block; itself a valid scenario
   file, ``hydro-ftc simulate DIR/params.yaml`` reproduces the run offline);
   ``DIR/graph.yaml``: the graph parameters (mode, observers; use_sim_time for the recorder in
   lockstep, and for controller/detector only with ``--sim-time``; bag_path for the
   recorder).
3. Processes, each ``sys.executable -m hydro_ftc.ros.<x>_node --ros-args --params-file
   DIR/params.yaml --params-file DIR/graph.yaml``, in its own session (process group), with
   ``graph_environment()`` (one ROS_DOMAIN_ID for the whole run), logs in ``DIR/logs/<x>.log``:
   the recorder first (if ``hydro_ftc.ros.recorder_node`` exists and not ``--no-record``),
   then controller and detector, the plant last, each pinned to the CPUs of ``--cpus``
   (:func:`cpu_placement`). The plant itself waits until controller,
   detector and the observers are subscribed (see hydro_ftc/ros/graph.py).
4. Progress on stderr about once a second (simulated time, real-time factor, I_m) from
   ``/hydro/run_status`` and the detector's ``/diagnostics``.
5. The plant exits at the end of the run (``/hydro/run_status`` = done); controller and
   detector follow; the recorder is stopped last (SIGINT, then SIGTERM/SIGKILL after a grace
   period). Ctrl-C/SIGTERM stops the nodes the same way. ``DIR/run.json`` records exit codes,
   CPU seconds per process, wall and simulated time, the domain id and the plant's summary.
   The exit status is non-zero if any node failed (130 after an interrupt).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import yaml

from .graph_env import graph_environment
from .params import ParameterError, load_scenario, parse_assignment

GRACE_S = 5.0
RECORDER_GRACE_S = 20.0
NODE_ORDER = ('controller', 'detector', 'plant')
LOOP_NODES = ('plant', 'controller', 'detector')
CONTROLLER_RT_PRIORITY = 20
"""realtime: the controller's SCHED_FIFO priority (the others keep ``rt_priority``, 10): with
``--cpus auto`` it shares a CPU with detector and recorder and is on the state->command path.
At equal priority the state->command latency p99 was 2.0-10 ms there, at 20 0.6-0.8 ms."""


def _nest(flat):
    tree = {}
    for key, value in flat.items():
        node = tree
        parts = key.split('.')
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return tree


def write_params(out, scenario, mode, observers, record, sim_time=False):
    """Write DIR/params.yaml and DIR/graph.yaml; return their paths.

    ``sim_time``: run controller and detector with ``use_sim_time`` (lockstep only). Off by
    default: both take t_k from the sample's ``t_s`` field and time their timers on the steady
    clock, so a /clock subscription would only cost one DDS delivery and callback per sample
    and node. The recorder always uses sim time in lockstep (bag log times = simulated time).
    """
    params = out / 'params.yaml'
    header = (f'# hydro-ftc run: effective parameters of scenario {scenario.name!r} '
              f'({scenario.source})\n')
    params.write_text(header + yaml.safe_dump({'/**': {'ros__parameters': _nest(
        scenario.flat())}}, sort_keys=False))
    graph = {'/**': {'ros__parameters': {'mode': mode, 'observers': ','.join(observers)}}}
    if mode == 'realtime':
        graph['/controller'] = {'ros__parameters': {'rt_priority': CONTROLLER_RT_PRIORITY}}
    if mode == 'lockstep':
        for name in (('controller', 'detector') if sim_time else ()):
            graph[f'/{name}'] = {'ros__parameters': {'use_sim_time': True}}
        if record:  # simulated log times from the recorded /clock (no TimeSource)
            graph['/recorder'] = {'ros__parameters': {'sim_time_from_clock': True}}
    if record:
        graph.setdefault('/recorder', {'ros__parameters': {}})
        graph['/recorder']['ros__parameters']['bag_path'] = str(out / 'bag')
    gpath = out / 'graph.yaml'
    gpath.write_text('# hydro-ftc run: graph parameters (the plant is the /clock source and '
                     'does not use sim time)\n' + yaml.safe_dump(graph, sort_keys=False))
    return params, gpath


SUMMARY_TAG = 'HYDRO_FTC_SUMMARY '


def plant_summary_from_log(path):
    """A 'done' run status rebuilt from the plant's ``HYDRO_FTC_SUMMARY`` log line, or None.

    The launcher's watcher can miss the latched ``done`` when a short run ends before the
    watcher's reader has matched the plant's status writer (the plant does not wait for it);
    the plant prints the same summary to its log.
    """
    try:
        lines = Path(path).read_text(errors='replace').splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        if line.startswith(SUMMARY_TAG):
            try:
                summary = json.loads(line[len(SUMMARY_TAG):])
            except ValueError:
                return None
            if summary.get('samples') != summary.get('n_samples'):
                return None
            return {'state': 'done', 'summary': summary, 't_s': summary.get('sim_s'),
                    'last_sample': summary.get('samples', 0) - 1, 'source': 'plant log'}
    return None


def _recorder_fifo():
    """SCHED_FIFO at the nodes' default priority, if permitted (else unchanged)."""
    from .ros.params import NODE_DEFAULTS
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(NODE_DEFAULTS['rt_priority']))
    except (PermissionError, OSError, AttributeError):
        pass


def _child_setup(cpus, fifo):
    """preexec_fn of a child: CPU affinity (``cpus``, a set, or None) and recorder FIFO."""
    if not cpus and not fifo:
        return None

    def setup():
        if cpus:
            os.sched_setaffinity(0, cpus)
        if fifo:
            _recorder_fifo()
    return setup




def cpu_placement(spec, mode='lockstep', available=None):
    """Per-process CPU sets from ``--cpus`` (``{name: set of cpu ids}``; empty = no pinning).

    ``auto`` (with two or more CPUs allowed; with one nothing is pinned), measured on this
    2-vCPU VM (docs/architecture.md, "Lockstep speed", "Realtime mode"):

    * lockstep: plant, controller and detector share the first CPU, the recorder gets the
      second. A DDS delivery that wakes a thread on the other CPU costs ~2.5x the CPU of one on
      the same CPU (inter-processor wake-ups are VM exits), and the lockstep loop is serial
      (state -> command -> state), so one shared CPU runs it fastest.
    * realtime: the plant alone on the first CPU; controller, detector and recorder on the
      second (the launcher also gives the controller a higher SCHED_FIFO priority,
      :data:`CONTROLLER_RT_PRIORITY`, so that it runs first when a state arrives there). The
      plant's tick then never waits behind another node's equal-priority FIFO thread (all
      three loop nodes on one CPU was the worst placement for realtime).

    ``off``: no pinning. Otherwise ``NAME=CPU[+CPU...]`` items separated by commas, e.g.
    ``plant=0,controller=0,detector=1,recorder=1``.
    """
    allowed = sorted(available if available is not None else os.sched_getaffinity(0))
    spec = (spec or 'auto').strip()
    if spec == 'off':
        return {}
    if spec == 'auto':
        if len(allowed) < 2:
            return {}
        first, second = {allowed[0]}, {allowed[1]}
        if mode == 'realtime':
            return {'plant': first, 'controller': second, 'detector': second,
                    'recorder': second}
        return {**{n: first for n in LOOP_NODES}, 'recorder': second}
    out = {}
    for item in spec.split(','):
        name, sep, cpus = item.partition('=')
        name = name.strip()
        if not sep or name not in LOOP_NODES + ('recorder',):
            raise ValueError(f'--cpus item {item!r}: expected NAME=CPU[+CPU...] with NAME one '
                             f'of {", ".join(LOOP_NODES + ("recorder",))}')
        try:
            ids = {int(c) for c in cpus.split('+')}
        except ValueError:
            raise ValueError(f'--cpus item {item!r}: CPU ids must be integers') from None
        bad = sorted(ids - set(allowed))
        if bad:
            raise ValueError(f'--cpus item {item!r}: CPU {bad} not available (allowed: '
                             f'{allowed})')
        out[name] = ids
    return out


class Child:
    """One node process in its own session."""

    def __init__(self, name, cmd, env, log_path, preexec_fn=None):
        self.name = name
        self.cmd = cmd
        self.log_path = log_path
        self.log = open(log_path, 'wb')
        self.proc = subprocess.Popen(cmd, env=env, stdout=self.log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True,
                                     preexec_fn=preexec_fn)
        self.pid = self.proc.pid
        self.t_start = time.monotonic()
        self.code = None
        self.cpu = None  # (user, sys) seconds at exit (wait4 rusage = /proc/<pid>/stat utime+stime)
        self.wall = None

    def poll(self):
        if self.code is None:
            try:
                pid, status, ru = os.wait4(self.pid, os.WNOHANG)
            except ChildProcessError:
                pid, status, ru = self.pid, 0, None
            if pid == self.pid:
                self.code = os.waitstatus_to_exitcode(status)
                self.proc.returncode = self.code
                self.cpu = (ru.ru_utime, ru.ru_stime) if ru else None
                self.wall = time.monotonic() - self.t_start
                self.log.close()
        return self.code

    def signal(self, sig):
        if self.poll() is None:
            try:
                os.killpg(self.pid, sig)
            except ProcessLookupError:
                pass

    def wait(self, timeout):
        deadline = time.monotonic() + timeout
        while self.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        return self.code

    def stop(self, grace):
        """SIGINT to the group, wait, then SIGTERM, then SIGKILL."""
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            if self.poll() is not None:
                break
            self.signal(sig)
            self.wait(wait)
        return self.code

    def record(self):
        return {'pid': self.pid, 'cmd': self.cmd, 'exit_code': self.code, 'log': str(self.log_path),
                'wall_s': self.wall,
                'cpu_user_s': self.cpu[0] if self.cpu else None,
                'cpu_sys_s': self.cpu[1] if self.cpu else None,
                'cpu_s': sum(self.cpu) if self.cpu else None}


class Watcher:
    """A small rclpy node in the launcher: run status and detector diagnostics (progress)."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.signals import SignalHandlerOptions
        from rclpy.task import Future
        from std_msgs.msg import String

        from . import topics
        from .ros import qos
        from .ros.messages import RUN_STATUS, parse_run_status
        from .ros.spin import spin

        self._rclpy = rclpy
        self._parse = parse_run_status
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('hydro_ftc_run')
        self.status = {}
        self.i_m = None
        self.node.create_subscription(String, RUN_STATUS, self._on_status, qos.LATCHED)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag,
                                      qos.DIAGNOSTICS)
        self.stop = Future()
        self.thread = threading.Thread(target=spin, args=(self.node,),
                                       kwargs={'stop_future': self.stop}, daemon=True)
        self.thread.start()

    def _on_status(self, msg):
        self.status = self._parse(msg)

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name == 'hydro_ftc/detector':
                for kv in st.values:
                    if kv.key == 'I_m':
                        self.i_m = kv.value

    def node_names(self):
        return set(self.node.get_node_names())

    def close(self):
        self.stop.set_result(None)
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown()


def _parser():
    ap = argparse.ArgumentParser(prog='hydro-ftc run', description=__doc__.split('\n')[0])
    ap.add_argument('scenario', help='scenario YAML (ros__parameters form)')
    ap.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    ap.add_argument('--controller', choices=('nrc', 'ftc'), default=None,
                    help='override design.controller')
    ap.add_argument('--out', help='output directory (default runs/<scenario>-<mode>-<time>)')
    ap.add_argument('--no-record', action='store_true', help='do not start the recorder')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='override a parameter (repeatable)')
    ap.add_argument('--observers', default='',
                    help='extra node names the run must wait for (comma-separated)')
    ap.add_argument('--sim-time', action='store_true',
                    help='lockstep: run controller and detector with use_sim_time too (off by '
                         'default: they take t_k from the sample, and a /clock subscription '
                         'costs one DDS delivery per sample and node; the recorder always '
                         'uses sim time)')
    ap.add_argument('--no-sim-time', action='store_true', help=argparse.SUPPRESS)
    ap.add_argument('--cpus', default='auto', metavar='auto|off|NAME=CPU[+CPU],...',
                    help='CPU affinity of the processes (default auto: plant, controller and '
                         'detector on the first allowed CPU, the recorder on the second)')
    ap.add_argument('--quiet', action='store_true', help='no progress lines')
    return ap


def main(argv=None) -> int:
    """Entry point of ``hydro-ftc run``; returns the exit status."""
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        overrides = dict(parse_assignment(a) for a in args.set)
        if args.controller:
            overrides['design.controller'] = args.controller
        scenario = load_scenario(args.scenario, overrides)
        affinity = cpu_placement(args.cpus, args.mode)
    except (ParameterError, ValueError) as exc:  # ValueError: a bad --cpus item
        print(f'hydro-ftc run: {exc}', file=sys.stderr)
        return 2
    record = (not args.no_record
              and importlib.util.find_spec('hydro_ftc.ros.recorder_node') is not None)
    stamp = time.strftime('%Y%m%d-%H%M%S')
    out = Path(args.out or f'runs/{scenario.name}-{args.mode}-{stamp}').resolve()
    (out / 'logs').mkdir(parents=True, exist_ok=True)
    observers = (['recorder'] if record else []) + [
        s.strip() for s in args.observers.split(',') if s.strip()]
    params, graph = write_params(out, scenario, args.mode, observers, record,
                                 sim_time=args.sim_time and not args.no_sim_time)

    env = graph_environment()
    env['ROS_LOG_DIR'] = str(out / 'logs' / 'ros')
    env.setdefault('PYTHONUNBUFFERED', '1')
    for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID'):
        os.environ[key] = env[key]
    domain = int(env['ROS_DOMAIN_ID'])

    interrupted = []

    def on_signal(signum, frame):
        interrupted.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    watcher = Watcher()
    children = {}
    t0 = time.monotonic()
    failed = False
    sim_s = 0.0

    def start(name):
        module = f'hydro_ftc.ros.{name}_node'
        cmd = [sys.executable, '-m', module, '--ros-args', '--params-file', str(params),
               '--params-file', str(graph)]
        # realtime: the recorder gets SCHED_FIFO too - at normal priority the three FIFO nodes
        # starved it and a 20 s run lost ~40 % of the samples in the bag
        fifo = name == 'recorder' and args.mode == 'realtime'
        preexec = _child_setup(affinity.get(name), fifo)
        children[name] = Child(name, cmd, env, out / 'logs' / f'{name}.log', preexec)

    def say(text):
        if not args.quiet:
            print(f'[hydro-ftc run] {text}', file=sys.stderr, flush=True)

    try:
        say(f'{scenario.name}: {scenario.n_samples} samples, mode {args.mode}, controller '
            f'{scenario.design.controller}, ROS_DOMAIN_ID {domain}, out {out}')
        if record:
            start('recorder')
            deadline = time.monotonic() + 30.0
            while ('recorder' not in watcher.node_names() and not interrupted
                   and children['recorder'].poll() is None and time.monotonic() < deadline):
                time.sleep(0.05)
            if children['recorder'].poll() is not None:
                say(f'recorder exited early ({children["recorder"].code}); see its log')
                failed = True
        if not failed:
            for name in NODE_ORDER:
                start(name)
        last_print = time.monotonic()
        last_sim = (time.monotonic(), 0.0)
        done_at = None
        nodes = [children[n] for n in NODE_ORDER if n in children]
        while nodes and not interrupted:
            time.sleep(0.05)
            st = watcher.status
            sim_s = float(st.get('t_s', sim_s) or 0.0)
            if any(c.poll() not in (None, 0) for c in nodes):
                bad = [f'{c.name} ({c.code})' for c in nodes if c.code not in (None, 0)]
                say('node failed: ' + ', '.join(bad) + f'; logs in {out / "logs"}')
                failed = True
                break
            if children['plant'].poll() is not None:
                break
            now = time.monotonic()
            if st.get('state') in ('done', 'aborted'):
                # The plant has published its summary and had its writers acknowledged; a
                # plant still alive long after that is stuck in DDS teardown (seen once with
                # Fast DDS 2.14: participant destruction spinning in set_listener while a
                # discovery thread waits on its lock). Stop it instead of waiting forever.
                done_at = done_at or now
                if now - done_at > GRACE_S + 10.0:
                    say(f'plant still running {now - done_at:.0f} s after "{st["state"]}"; '
                        'stopping it')
                    break
            if now - last_print >= 1.0:
                rtf = (sim_s - last_sim[1]) / (now - last_sim[0])
                last_sim = (now, sim_s)
                last_print = now
                say(f't = {sim_s:7.2f} / {scenario.sim.duration_s:g} s   RTF {rtf:5.2f}x   '
                    f'I_m = {watcher.i_m if watcher.i_m is not None else "-"}   '
                    f'[{st.get("state", "starting")}]')
        if not interrupted and not failed:
            for c in nodes:  # controller and detector exit on run_status done
                c.wait(GRACE_S + 10.0)
        for c in nodes:
            c.stop(GRACE_S)
        if 'recorder' in children:
            children['recorder'].stop(RECORDER_GRACE_S)
    finally:
        for c in children.values():
            if c.poll() is None:
                c.stop(1.0)
        final = watcher.status
        if final.get('state') not in ('done', 'aborted') and 'plant' in children:
            final = plant_summary_from_log(children['plant'].log_path) or final
        watcher.close()
        for s, h in old.items():
            signal.signal(s, h)
    wall = time.monotonic() - t0
    summary = final.get('summary') if isinstance(final, dict) else None
    codes = {n: c.code for n, c in children.items()}
    ok = not failed and not interrupted and all(c == 0 for c in codes.values()) and \
        final.get('state') == 'done'
    run = {'scenario': scenario.name, 'scenario_file': str(Path(args.scenario).resolve()),
           'mode': args.mode, 'controller': scenario.design.controller, 'out': str(out),
           'domain_id': domain,
           'discovery_range': env.get('ROS_AUTOMATIC_DISCOVERY_RANGE'),
           'record': record, 'observers': observers, 'wall_s': wall,
           'cpu_affinity': {n: sorted(c) for n, c in affinity.items() if n in children},
           'sim_s': float(final.get('t_s', sim_s) or 0.0), 'n_samples': scenario.n_samples,
           'final_status': final.get('state'), 'interrupted': bool(interrupted), 'ok': ok,
           'exit_codes': codes, 'nodes': {n: c.record() for n, c in children.items()},
           'plant_summary': summary}
    (out / 'run.json').write_text(json.dumps(run, indent=2) + '\n')
    if summary:
        say(f'{final.get("state")}: {summary.get("samples")} samples, sim {run["sim_s"]:g} s, '
            f'wall {wall:.2f} s, RTF {summary.get("rtf") or 0:.2f}x; exit codes {codes}')
    say(f'wrote {out / "run.json"}')
    if interrupted:
        return 130
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
