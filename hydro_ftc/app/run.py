"""``hydro-ftc run``: run a scenario through the real node graph (no ros2 launch needed).

    hydro-ftc run SCENARIO.yaml [--mode lockstep|realtime] [--controller nrc|ftc] [--out DIR]
                                [--overwrite] [--no-record] [--bag-compression zstd|lz4|none]
                                [--set KEY=VALUE ...]
                                [--observers NAMES] [--cpus auto|off|NAME=CPU[+CPU],...]
                                [--compose | --compose-loop | --no-compose]
                                [--no-intra-process-comms]

1. ``load_scenario`` validates the scenario (+ ``--set``/``--controller``), ``--cpus`` is
   parsed and ``--out`` claimed and checked (:func:`~.run_record.claim_out_dir`: a directory
   another run is using is refused; :func:`~.run_record.prepare_out_dir`: a directory holding a
   previous run is refused unless ``--overwrite``); any error is printed and the exit status
   is 2 before any process starts.
2. ``DIR/params.yaml`` (the effective SPECS parameters, itself a valid scenario file) and
   ``DIR/graph.yaml`` (mode, observers, recorder bag path, ...): :mod:`.run_record`.
3. Processes (:mod:`.supervisor`), each ``sys.executable -m hydro_ftc.ros.<x>_node --ros-args
   --params-file DIR/params.yaml --params-file DIR/graph.yaml``, own session, parent-death
   signal, ``graph_environment()`` (one ROS_DOMAIN_ID for the whole run), logs in
   ``DIR/logs/<x>.log``: the recorder (unless ``--no-record``), controller, detector and
   plant at once, each on the CPUs of ``--cpus`` (:mod:`.cpu_placement`). The plant itself
   waits until controller, detector and the observers are subscribed; a recorder that has not
   joined the graph within :data:`RECORDER_APPEAR_S` fails the run with its name.
   ``--compose``: the same nodes in one process instead, ``sys.executable -m hydro_ftc.ros.host
   --nodes ...`` with the same parameter files, logging to ``DIR/logs/graph.log``
   (:meth:`~.supervisor.Supervisor.start_composed`); each node keeps its name, parameters,
   topics and services. ``--compose-loop`` (the lockstep default, :data:`COMPOSE_DEFAULT`):
   plant, controller and detector in one process, the recorder in its own.
4. Progress on stderr about once a second (:mod:`.progress`).
5. The plant exits at the end of the run; controller and detector follow; the recorder is
   stopped last. If any node (the recorder included) exits unexpectedly, the launcher says
   which, with the end of its log, stops the whole graph at once and exits 1. Ctrl-C/SIGTERM
   stops the graph the same way (exit 130). A run that completed with contaminated inputs
   (rejected inputs or publishers not of the graph on its topics) is ``ok: false`` and exits
   :data:`EXIT_CONTAMINATED` (3). ``DIR/run.json`` is written atomically in every
   case; if even that fails (a full disk) the record goes to stderr and the exit status is 1.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

from ..graph_env import allocate_domain, confinement_settings, graph_environment
from ..core.traffic import traffic_report
from ..index_page import announce, write_run_index
from ..output import RUN_FORMAT
from ..core.params import ParameterError, load_scenario, parse_assignment, scenario_warnings
from .cpu_placement import LOOP_NODES, cpu_placement
from .hints import HintingParser, check_scenario_path
from .progress import Console, Progress, Watcher
from .run_record import (OutDirError, claim_out_dir, node_summary_from_log,
                         plant_summary_from_log, prepare_out_dir, run_warnings, write_params,
                         write_run_json)
from .supervisor import GRACE_S, Supervisor

NODE_ORDER = ('controller', 'detector', 'plant')
EXIT_CONTAMINATED = 3
"""Exit status of a run that completed but whose inputs were contaminated (``ok: false``,
``contaminated: true`` in run.json: a node rejected inputs or saw a publisher not of the graph
on its input topics, :func:`hydro_ftc.core.traffic.traffic_report`)."""
DEFAULT_OUT = 'out/{name}-{mode}-{stamp}'
"""Where a run goes without --out: under out/, as every command's default output (README)."""
RECORDER_APPEAR_S = 30.0
"""A recorder started in a process of its own that is not on the graph this long after its
start fails the run, named (the loop, started with it, waits for it as an observer)."""
STUCK_AFTER_DONE_S = GRACE_S + 10.0
COMPOSE_DEFAULT = {'lockstep': 'loop', 'realtime': 'none'}
"""How the nodes share processes by default, per mode (``all``: every node in one process,
``loop``: the loop nodes in one and the recorder in its own, ``none``: one process each).
lockstep: the loop composed and the recorder beside it, measured fastest (the bag's work on
the other core; docs/architecture.md, "Lockstep speed"); realtime: separate processes, so
that a stalled detector cannot stall the plant's tick."""


def parser() -> argparse.ArgumentParser:
    ap = HintingParser(prog='hydro-ftc run', description=(
        'run a scenario through the real node graph (plant, controller, detector, recorder '
        'as ROS 2 processes; no ros2 launch needed)'))
    ap.add_argument('scenario', help='scenario YAML (ros__parameters form)')
    ap.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    ap.add_argument('--controller', choices=('nrc', 'ftc'), default=None,
                    help='override design.controller')
    ap.add_argument('--out', help='output directory (default out/<scenario>-<mode>-<time>)')
    ap.add_argument('--overwrite', action='store_true',
                    help='if --out holds a previous run (bag, run.json), remove its files '
                         '(bag, run.json, params.yaml, graph.yaml, logs) first; without it such '
                         'a directory is refused')
    ap.add_argument('--no-record', action='store_true', help='do not start the recorder')
    ap.add_argument('--bag-compression', choices=('zstd', 'lz4', 'none'), default=None,
                    help='MCAP chunk compression of the bag (default: the recorder\'s, zstd)')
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
                    help='CPU affinity of the processes (default auto: lockstep pins nothing; '
                         'realtime puts the plant on the first allowed CPU, the others on the '
                         'second)')
    ap.add_argument('--compose', dest='compose', action='store_const', const='all',
                    default=None,
                    help='every node (recorder included) in one process on one executor')
    ap.add_argument('--compose-loop', dest='compose', action='store_const', const='loop',
                    help='plant, controller and detector in one process, the recorder in '
                         'its own (default: lockstep this, realtime one process per node)')
    ap.add_argument('--no-compose', dest='compose', action='store_const', const='none',
                    help='one process per node')
    ap.add_argument('--no-intra-process-comms', action='store_true',
                    help='composed loop nodes exchange every message through DDS too '
                         '(use_intra_process_comms false; default: in-process delivery, DDS '
                         'only for subscribers outside the process)')
    ap.add_argument('--quiet', action='store_true', help='no progress lines')
    return ap


def _node_cmd(name: str, params: Path, graph: Path) -> list[str]:
    return [sys.executable, '-m', f'hydro_ftc.ros.{name}_node', '--ros-args',
            '--params-file', str(params), '--params-file', str(graph)]


def _host_cmd(names: list[str], params: Path, graph: Path) -> list[str]:
    return [sys.executable, '-m', 'hydro_ftc.ros.host', '--nodes', ','.join(names),
            '--ros-args', '--params-file', str(params), '--params-file', str(graph)]


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``hydro-ftc run``; returns the exit status."""
    args = parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    claims = []
    try:
        return _main(args, claims)
    finally:
        for claim in claims:
            claim.release()


def _main(args: argparse.Namespace, claims: Any) -> int:
    console = Console(args.quiet)
    try:
        overrides = dict(parse_assignment(a) for a in args.set)
        if args.controller:
            overrides['design.controller'] = args.controller
        scenario = load_scenario(check_scenario_path(args.scenario), overrides)
        for text in scenario_warnings(scenario):
            print(f'hydro-ftc run: warning: {text}', file=sys.stderr)
        affinity = cpu_placement(args.cpus, args.mode)
        stamp = time.strftime('%Y%m%d-%H%M%S')
        out = Path(args.out or DEFAULT_OUT.format(name=scenario.name, mode=args.mode,
                                                   stamp=stamp)).resolve()
        claims.append(claim_out_dir(out))  # held until the run ends: one run per directory
        removed = prepare_out_dir(out, overwrite=args.overwrite)
        record = not args.no_record
        observers = (['recorder'] if record else []) + [
            s.strip() for s in args.observers.split(',') if s.strip()]
        params, graph = write_params(out, scenario, args.mode, observers, record,
                                     sim_time=args.sim_time and not args.no_sim_time,
                                     compression=args.bag_compression,
                                     intra_process=not args.no_intra_process_comms)
    except (ParameterError, ValueError, OutDirError, OSError) as exc:
        # ValueError: a bad --cpus item; OSError: params.yaml/graph.yaml not writable
        print(f'hydro-ftc run: {exc}', file=sys.stderr)
        return 2
    if removed:
        console.say(f'--overwrite: removed {", ".join(removed)} of the previous run in {out}')

    # a private domain id, reserved on this machine for the run (flock'ed lock file held by the
    # launcher and passed to every child, so it stays reserved until the last one exits);
    # a user's exported ROS_DOMAIN_ID is used as it is
    lease = None if 'ROS_DOMAIN_ID' in os.environ else allocate_domain()
    env = graph_environment(lease=lease)
    env['ROS_LOG_DIR'] = str(out / 'logs' / 'ros')
    env.setdefault('PYTHONUNBUFFERED', '1')
    for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID'):
        os.environ[key] = env[key]
    domain = int(env['ROS_DOMAIN_ID'])

    sup = Supervisor(env, out / 'logs', affinity, fifo_recorder=args.mode == 'realtime',
                     pass_fds=[lease.fd] if lease is not None else [])
    t0 = time.monotonic()
    state = {'sim_s': 0.0, 'final': {}, 'stuck': False, 'launcher_error': None}
    from ..ros.host import rclpy_process  # signals only recorded; restored at the end
    nodes: list = []  # the watcher's, destroyed after run.json is written
    with rclpy_process([], nodes, restore=True) as interrupted:
        watcher = None
        try:
            watcher = Watcher(nodes)
            _supervise(args, scenario, sup, watcher, interrupted, console, params, graph,
                       record, domain, out, state)
        except Exception as exc:
            state['launcher_error'] = f'{type(exc).__name__}: {exc}'
            raise
        finally:
            sup.stop(grace=1.0 if state['launcher_error'] else GRACE_S)
            final = watcher.status if watcher is not None else {}
            if final.get('state') not in ('done', 'aborted') and 'plant' in sup.children:
                final = plant_summary_from_log(sup.children['plant'].log_path) or final
            run = _run_record(args, scenario, out, domain, env, record, observers, affinity,
                              sup, final, state, bool(interrupted), time.monotonic() - t0)
            written = _write_record(out, run, console)
            if watcher is not None:  # after run.json: a hung DDS teardown cannot lose it
                watcher.close()
        if sup.failure is not None:
            console.error(f'run failed: {sup.failure.node} {sup.failure.reason} '
                          f'(details above and in run.json)')
        if interrupted:
            console.error(interrupted_text(run['sim_s'], scenario.sim.duration_s, out, record))
        if not written:
            return 1
        announce(write_run_index, out, console.error)  # the page of every output (also --quiet)
        if interrupted:
            return 130
        if run['completed'] and run['contaminated']:
            return EXIT_CONTAMINATED
        return 0 if run['ok'] else 1


def _supervise(args: argparse.Namespace, scenario: Any, sup: Supervisor, watcher: Any,
               interrupted: Any, console: Console, params: Path, graph: Path,
               record: bool, domain: int, out: Path, state: dict) -> None:
    """Start the graph, follow it to its end (or a failure or an interrupt), stop it."""
    console.say(f'{scenario.name}: {scenario.n_samples} samples, mode {args.mode}, controller '
                f'{scenario.design.controller}, ROS_DOMAIN_ID {domain}, out {out}')
    compose = args.compose or COMPOSE_DEFAULT[args.mode]
    if compose == 'all':
        names = (['recorder'] if record else []) + list(NODE_ORDER)
        sup.start_composed(names, _host_cmd(names, params, graph))
    else:  # the recorder and the loop together: the plant waits for its observers
        if record:
            sup.start('recorder', _node_cmd('recorder', params, graph))
        if compose == 'loop':
            sup.start_composed(list(NODE_ORDER), _host_cmd(list(NODE_ORDER), params, graph))
        else:
            for name in NODE_ORDER:
                sup.start(name, _node_cmd(name, params, graph))
    progress = Progress(console, scenario.sim.duration_s, time.monotonic())
    done_at = None
    plant = sup.children.get('plant')
    awaited = 'recorder' if record and compose != 'all' else None
    while plant is not None and not interrupted and sup.check() is None:
        time.sleep(0.05)
        st = watcher.status
        state['sim_s'] = float(st.get('t_s', state['sim_s']) or 0.0)
        if sup.check() is not None or plant.poll() is not None:
            break
        now = time.monotonic()
        if awaited is not None and awaited in watcher.node_names():
            awaited = None
        elif awaited is not None and now - sup.children[awaited].t_start > RECORDER_APPEAR_S:
            sup.fail(awaited, f'did not join the graph within {RECORDER_APPEAR_S:g} s')
            break
        if st.get('state') in ('done', 'aborted'):
            # The plant has published its summary and had its writers acknowledged; a plant
            # still alive long after that is stuck in DDS teardown (seen once with Fast DDS
            # 2.14: participant destruction spinning in set_listener while a discovery thread
            # waits on its lock). Stop it instead of waiting forever.
            done_at = done_at or now
            if now - done_at > STUCK_AFTER_DONE_S:
                console.say(f'plant still running {now - done_at:.0f} s after '
                            f'"{st["state"]}"; stopping it')
                state['stuck'] = True
                break
        progress.update(now, state['sim_s'], watcher.i_m, st.get('state'))
    failure = sup.check()
    if interrupted and failure is None:
        console.error(f'interrupted ({signal_names(interrupted.received)}) at '
                      f'{state["sim_s"]:.1f} of {scenario.sim.duration_s:g} s: stopping the graph')
    if failure is not None:
        console.error(f'node failure: {failure.text()}')
        console.error('stopping the graph')
    elif not interrupted and not state['stuck']:
        deadline = time.monotonic() + GRACE_S + 10.0
        for c in sup.loop_children():  # controller and detector exit on run_status done
            while c.poll() is None and not interrupted and time.monotonic() < deadline:
                time.sleep(0.02)
                if sup.check() is not None:
                    break
        failure = sup.check()
        if failure is not None:
            console.error(f'node failure: {failure.text()}')
    sup.stop()


def final_status(final: Any, interrupted: bool) -> Any:
    """run.json's ``final_status``: the plant's last run status (``done``, ``aborted``, ...), but
    ``interrupted`` when the launcher was interrupted before the plant said ``done`` or
    ``aborted`` (its last status was then ``running``, which the run no longer is)."""
    state = final.get('state') if isinstance(final, dict) else None
    if interrupted and state not in ('done', 'aborted'):
        return 'interrupted'
    return state


def signal_names(signals: Any) -> str:
    """'SIGINT' (or 'SIGINT, SIGTERM') of the signal numbers the launcher caught."""
    names = []
    for number in signals:
        try:
            name = signal.Signals(number).name
        except ValueError:
            name = f'signal {number}'
        if name not in names:
            names.append(name)
    return ', '.join(names) or 'interrupt'


def interrupted_text(sim_s: float, duration_s: float, out: Path, record: bool) -> str:
    """The launcher's last line after an interrupt: how far the run got and what is left."""
    kept = (f'the bag {out / "bag"} holds the run up to there (hydro-ftc analyze reports it as '
            f'a partial run)' if record else 'nothing was recorded (--no-record)')
    return (f'interrupted at {sim_s:.1f} of {duration_s:g} s (simulated time); {kept}; '
            f'run.json final_status: interrupted')


def _run_record(args: argparse.Namespace, scenario: Any, out: Path, domain: int,
                env: dict[str, str], record: bool, observers: list[str], affinity: Any,
                sup: Supervisor, final: Any, state: dict, interrupted: bool,
                wall: float) -> dict[str, Any]:
    summary = final.get('summary') if isinstance(final, dict) else None
    nodes = {n: node_summary_from_log(c.log_path, n if c.hosts else None)
             for n, c in sup.children.items() if n in ('controller', 'detector')}
    codes = sup.codes()
    traffic = traffic_report(summary, nodes)
    completed = (sup.failure is None and not interrupted and state['launcher_error'] is None
                 and sup.clean_exits() and final.get('state') == 'done')
    ok = completed and not traffic['contaminated']
    warnings = run_warnings(summary, nodes) + sup.teardown_warnings()
    if traffic['contaminated']:
        warnings.append('inputs contaminated by traffic not of this graph (the run is not ok): '
                        + traffic['text'])
    return {'format': RUN_FORMAT, 'scenario': scenario.name,
            'scenario_file': str(Path(args.scenario).resolve()),
            'mode': args.mode, 'controller': scenario.design.controller, 'out': str(out),
            'composed': bool(sup.children) and all(c.hosts for c in sup.processes()),
            'layout': args.compose or COMPOSE_DEFAULT[args.mode],
            'use_intra_process_comms': not args.no_intra_process_comms,
            'domain_id': domain,
            # the plant's run (its summary, from its log; else its last status): analyze of
            # this directory keeps that run's messages only (issue 27)
            'run_id': (summary or {}).get('run_id') or final.get('run_id'),
            'discovery_range': env.get('ROS_AUTOMATIC_DISCOVERY_RANGE'),
            'dds_confinement': confinement_settings(env).mode,
            'record': record, 'observers': observers, 'wall_s': wall,
            'cpu_affinity': {n: sorted(c) for n, c in affinity.items() if n in sup.children},
            'sim_s': float(final.get('t_s', state['sim_s']) or 0.0),
            'n_samples': scenario.n_samples,
            'final_status': final_status(final, interrupted), 'interrupted': interrupted,
            'ok': ok,
            'completed': completed, 'contaminated': traffic['contaminated'],
            'traffic': {k: traffic[k] for k in ('rejected_inputs', 'stray_publishers')},
            'failure': sup.failure.record() if sup.failure is not None else None,
            'launcher_error': state['launcher_error'],
            'exit_codes': codes, 'nodes': {n: c.record() for n, c in sup.children.items()},
            'plant_summary': summary, 'node_summaries': nodes,
            'warnings': warnings}


def _write_record(out: Path, run: dict, console: Console) -> bool:
    """Write run.json; on failure (e.g. ENOSPC) print the record on stderr. True if written."""
    summary = run['plant_summary']
    for text in run.get('warnings') or ():
        console.error(f'warning: {text}')
    if summary:
        console.say(f'{run["final_status"]}: {summary.get("samples")} samples, sim '
                    f'{run["sim_s"]:g} s, wall {run["wall_s"]:.2f} s, RTF '
                    f'{summary.get("rtf") or 0:.2f}x; exit codes {run["exit_codes"]}')
    try:
        path = write_run_json(out, run)
    except OSError as exc:
        console.error(f'cannot write {out / "run.json"} ({exc.strerror or exc}); the run '
                      f'record follows')
        try:
            print(json.dumps(run, indent=2), file=sys.stderr, flush=True)
        except OSError:
            pass
        return False
    console.say(f'wrote {path}')
    return True


__all__ = ['main', 'parser', 'NODE_ORDER', 'LOOP_NODES']

if __name__ == '__main__':
    sys.exit(main())
