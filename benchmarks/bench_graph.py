"""Benchmark of the node graph (plant, controller, detector; separate processes or composed).

    .venv/bin/python benchmarks/bench_graph.py [--lockstep-duration 10] [--lockstep-runs 3]
                                               [--placements 'auto;off'] [--floor-round-trips 10000]
                                               [--layouts 'composed-loop;composed-loop-intra-off']
                                               [--realtime-duration 60]
                                               [--scenario config/scenarios/case1.yaml]
                                               [--cpus auto] [--realtime-record]
                                               [--topology 'today;logs;norec']
                                               [--baseline DIR [--baseline DIR2]]
                                               [--skip-lockstep] [--skip-realtime]

floor: the 2-process rclpy ping-pong (benchmarks/rclpy_pingpong.py: EventsExecutor, reliable,
the nodes' QoS and raw-CDR hot path, no physics), measured in the same run, unpinned and with
the two processes on different CPUs; the floor is the faster of the two (median of
``--lockstep-runs`` each), measured before and after the lockstep runs (the machine is shared).
lockstep: steps/s of ``hydro-ftc run --mode lockstep`` for each ``--placements`` item (``--cpus``
value; default ``auto`` - the default of ``hydro-ftc run`` - and ``off``), without and with the
recorder, for each ``--layouts`` item (``separate``: one process per node, ``--no-compose``;
``composed``: all in one process, ``--compose``; ``composed-loop``: the loop nodes in one, the
recorder in its own, ``--compose-loop``; ``composed-intra-off``, ``composed-loop-intra-off``:
the same with ``--no-intra-process-comms``, every message through DDS), as a ratio to the
floor (target: composed
with the recorder >= 100 % of the floor; the default placement never slower than ``--cpus
off``), from the plant's run summary (wall time
from the first published state to the last command; ``--lockstep-runs`` runs each, median),
with the round trip and the CPU seconds per process.
topology floor: the same window also runs the graph's skeleton (benchmarks/topology_floor.py:
plant, controller, detector, recorder exchanging the graph's real messages per sample - topics,
QoS, raw CDR, run token - with no physics, detection or bookkeeping) for each ``--topology``
pattern, interleaved with the lockstep runs, and prints each beside the real graph's ratio: the
skeleton's ratio is what this topology can reach at all; the rest of the real graph's gap is its
per-sample Python.
realtime: messages lost per topic (seen by an observer node in this process, which the graph
waits for; with ``--realtime-record`` the recorder and its bag instead; the on-change
/hydro/fault_flag is expected once at the start and once per I_m transition of the recorded
detector_status, not once per sample), ticks on time (%), tick lateness and the first skipped
periods, state->command latency median/p99/max (measured by the plant), CPU seconds and % of
one core per process (utime + stime, the counters of /proc/<pid>/stat, taken from wait4's
rusage when each process exits).
"""
import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'test'))

sys.path.insert(0, str(ROOT / 'benchmarks'))

import rclpy_pingpong  # noqa: E402
import topology_floor  # noqa: E402
from graph_support import SAMPLE_TOPICS, Probe, finish, launch, write_scenario  # noqa: E402
from hydro_ftc.core import topics  # noqa: E402


LAYOUTS = ('separate', 'composed', 'composed-intra-off', 'composed-loop',
           'composed-loop-intra-off')


def median(values):
    values = sorted(values)
    return values[len(values) // 2] if values else None


def measure_floor(round_trips, runs):
    """``{label: median steps/s}`` of the ping-pong, unpinned and across two CPUs."""
    import os
    cpus = sorted(os.sched_getaffinity(0))
    layouts = {'unpinned': (None, None)}
    if len(cpus) >= 2:
        layouts[f'ping CPU {cpus[0]}, pong CPU {cpus[1]}'] = (cpus[1], cpus[0])
    out = {}
    for label, pin in layouts.items():
        got = [rclpy_pingpong.measure_retry(round_trips, cpus=pin)['steps_per_s']
               for _ in range(runs)]
        out[label] = (median(got), got)
    return out


def print_floor(floor, when):
    best = max(v[0] for v in floor.values())
    print(f'rclpy ping-pong floor ({when}): ' + '; '.join(
        f'{label} {med:.0f} steps/s (runs: {", ".join(f"{g:.0f}" for g in got)})'
        for label, (med, got) in floor.items()) + f' -> floor {best:.0f} steps/s')
    return best


def fault_flag_expected(bag_dir):
    """Messages the on-change /hydro/fault_flag should have in the bag: one at the start and
    one per change of i_m in the recorded /hydro/detector_status."""
    from hydro_ftc.bag.reader import read_messages
    from hydro_ftc.ros.messages import RawCodec
    codec = RawCodec(topics.DETECTOR_STATUS_FIELDS)
    i = topics.DETECTOR_STATUS_RECORD.index('i_m')
    flags = [codec.decode(m.data)[i] for m in read_messages(bag_dir, [topics.DETECTOR_STATUS])]
    return (1 + sum(a != b for a, b in zip(flags, flags[1:]))) if flags else 0


def run(scenario_file, out, mode, probe, record=False, cpus='auto', tree=None, layout=None):
    if tree is None:
        proc = launch(scenario_file, out, '--mode', mode, '--cpus', cpus,
                      observers='probe' if probe else '', env=probe.env if probe else None,
                      record=record, layout=layout)
    else:  # another checkout's code (--baseline), with this venv
        import subprocess
        from hydro_ftc.graph_env import graph_environment
        env = dict(graph_environment(), PYTHONPATH=str(tree))
        proc = subprocess.Popen(
            [sys.executable, '-m', 'hydro_ftc.app.run', str(scenario_file), '--out', str(out),
             '--quiet', '--mode', mode, '--cpus', cpus] + ([] if record else ['--no-record']),
            env=env, cwd=tree, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    code, _, err = finish(proc, timeout=3600)
    if code != 0:
        print(f'run --cpus {cpus} failed ({code}):\n{err}', file=sys.stderr)
    try:
        return json.loads((out / 'run.json').read_text())
    except (OSError, ValueError):
        return {}  # no run.json (e.g. a bad --cpus): the caller skips it


def print_topology(results, skeleton, floor, default):
    """The real graph's ratio to the floor beside its skeleton's (topology_floor)."""
    print(f'real graph vs its topology floor (steps/s, median [spread] of the runs, % of the '
          f'floor {floor:.0f}):')

    def line(label, values):
        med = median(values)
        print(f'    {label:<46} {med:6.0f} [{min(values):.0f}-{max(values):.0f}] = '
              f'{100 * med / floor:3.0f} %  (runs: {len(values)})')
    for record in (True, False):
        for layout in LAYOUTS:
            runs = results.get((record, default, layout))
            if runs:
                line(f'real graph, {layout}, {"with" if record else "without"} recorder',
                     [r['plant_summary']['steps_per_s'] for r in runs])
        for pattern in (('today', 'logs', 'logs_all') if record else ('norec',)):
            if pattern in skeleton:
                line(f'topology floor "{pattern}"', skeleton[pattern])
    today, real = skeleton.get('today'), results.get((True, default, 'separate'))
    if today and real:
        r = median([x['plant_summary']['steps_per_s'] for x in real])
        print(f'    with the recorder the real graph runs at {100 * r / median(today):.0f} % of '
              'its topology floor (the rest is per-sample Python: physics, detector, '
              'validation, bag)')


def print_summary(results, floor):
    """One table of every lockstep configuration: median steps/s and % of the floor, without
    and with the recorder (the figures docs/architecture.md "Lockstep speed" quotes)."""
    rows = sorted({(layout, cpus) for _, cpus, layout in results})
    print(f'summary (median steps/s, % of the 2-process floor {floor:.0f}):')
    print(f'    {"layout":<34} {"--cpus":<8} {"without recorder":>18} {"with recorder":>18}')
    for layout, cpus in rows:
        cells = []
        for record in (False, True):
            runs = results.get((record, cpus, layout))
            med = median([r['plant_summary']['steps_per_s'] for r in runs]) if runs else None
            cells.append(f'{med:.0f} ({100 * med / floor:.0f} %)' if med else '-')
        print(f'    {layout:<34} {cpus:<8} {cells[0]:>18} {cells[1]:>18}')


def cpu_table(runj):
    lines = []
    wall = runj['plant_summary']['wall_s'] if runj.get('plant_summary') else None
    seen = set()
    for name, rec in runj['nodes'].items():
        if rec['pid'] in seen:  # a composed process stands under each of its nodes' names
            continue
        seen.add(rec['pid'])
        name = 'graph' if runj.get('composed') else name
        cpu = rec['cpu_s']
        pct = f'{100.0 * cpu / rec["wall_s"]:.0f} % of a core over its {rec["wall_s"]:.1f} s'
        lines.append(f'    {name:<11} {cpu:7.2f} s CPU  ({pct})')
    if wall:
        lines.append(f'    (the run itself took {wall:.2f} s of wall time; process lifetimes '
                     'include start-up and discovery)')
    return '\n'.join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--scenario', default=str(ROOT / 'config' / 'scenarios' / 'case1.yaml'))
    ap.add_argument('--lockstep-duration', type=float, default=10.0)
    ap.add_argument('--realtime-duration', type=float, default=60.0)
    ap.add_argument('--lockstep-runs', type=int, default=3,
                    help='lockstep runs without and with the recorder (median reported)')
    ap.add_argument('--fault-time', type=float, default=None,
                    help='fault.t_f_s (default: half the duration)')
    ap.add_argument('--cpus', default='auto',
                    help='hydro-ftc run --cpus of the realtime run (default auto)')
    ap.add_argument('--placements', default='auto;off',
                    help='--cpus values of the lockstep runs, separated by ";" (e.g. '
                         '"auto;off;plant=0,controller=1,detector=0,recorder=1")')
    ap.add_argument('--layouts', default='composed-loop;composed-loop-intra-off',
                    help='process layouts of the lockstep runs, separated by ";" (separate, '
                         'composed, composed-loop, composed-intra-off, composed-loop-intra-off; '
                         'default: lockstep\'s default, composed-loop, with intra-process '
                         'delivery on and off)')
    ap.add_argument('--realtime-layouts', default='separate',
                    help='process layouts of the realtime run, separated by ";" (e.g. '
                         '"separate;composed")')
    ap.add_argument('--baseline', action='append', default=[], metavar='DIR',
                    help='also run the lockstep runs (first placement, the checkout\'s default '
                         'layout) with the code of another checkout DIR (e.g. `git archive` of '
                         'main unpacked there), interleaved with this one: a before/after ratio '
                         'measured in the same window; repeatable')
    ap.add_argument('--floor-round-trips', type=int, default=10000,
                    help='round trips of each rclpy ping-pong floor measurement')
    ap.add_argument('--realtime-record', action='store_true',
                    help='realtime run with the recorder too (observer and bag both checked)')
    ap.add_argument('--topology', default='today;logs;norec',
                    help='topology_floor patterns run beside the lockstep runs, separated by '
                         f'";" (of {", ".join(topology_floor.PATTERNS)}; "" for none)')
    ap.add_argument('--skip-lockstep', action='store_true')
    ap.add_argument('--skip-realtime', action='store_true')
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix='bench_graph_'))
    base = Path(args.scenario).resolve()

    def scen(duration, tag):
        return write_scenario(tmp / f'{tag}.yaml', base, {
            'sim.duration_s': duration,
            'fault.t_f_s': args.fault_time if args.fault_time else duration / 2})

    if not args.skip_lockstep:
        scen_file = scen(args.lockstep_duration, 'lockstep')
        floor_before = print_floor(measure_floor(args.floor_round_trips, args.lockstep_runs),
                                   'before the lockstep runs')
        results = {}
        skeleton = {}
        placements = args.placements.split(';')
        layouts = [x for x in args.layouts.split(';') if x]
        patterns = [p for p in args.topology.split(';') if p]
        from hydro_ftc.core.params import load_scenario
        samples = load_scenario(scen_file).n_samples
        # interleaved (run i of every configuration, then run i+1): the shared machine's load
        # drifts over minutes, and a block per configuration would measure the drift
        for i in range(args.lockstep_runs):
            for record in (False, True):
                for cpus in placements:
                    for layout in layouts:
                        tag = (f'{"rec" if record else "norec"}_{layout}_'
                               f'{cpus.replace("=", "").replace(",", "_")}')
                        r = run(scen_file, tmp / f'lockstep_{tag}_{i}', 'lockstep', None,
                                record=record, cpus=cpus, layout=layout)
                        if r.get('plant_summary'):
                            results.setdefault((record, cpus, layout), []).append(r)
                for j, baseline in enumerate(args.baseline):
                    r = run(scen_file, tmp / f'lockstep_baseline{j}_{record}_{i}', 'lockstep',
                            None, record=record, cpus=placements[0],
                            tree=Path(baseline).resolve())
                    if r.get('plant_summary'):
                        results.setdefault((record, placements[0],
                                            f'baseline {baseline}'), []).append(r)
            for pattern in patterns:
                skeleton.setdefault(pattern, []).append(
                    topology_floor.measure_retry(pattern, samples))
        for runs in results.values():
            runs.sort(key=lambda r: r['plant_summary']['steps_per_s'])
        floor_after = print_floor(measure_floor(args.floor_round_trips, args.lockstep_runs),
                                  'after the lockstep runs')
        floor = max(floor_before, floor_after)
        for (record, cpus, layout), runs in results.items():
            runj = runs[len(runs) // 2]
            s = runj['plant_summary']
            print(f'lockstep {layout}, --cpus {cpus}, {"with" if record else "without"} the '
                  f'recorder ({args.lockstep_duration:g} s simulated, {s["samples"]} samples, '
                  f'median of {len(runs)}; CPUs {runj.get("cpu_affinity") or "not pinned"}):')
            print(f'    {s["steps_per_s"]:.0f} steps/s = {100 * s["steps_per_s"] / floor:.0f} % '
                  f'of the floor {floor:.0f}; real-time factor {s["rtf"]:.2f}x; all runs: '
                  + ', '.join(f'{r["plant_summary"]["steps_per_s"]:.0f}' for r in runs))
            lat = s['latency_ms']
            print(f'    state->command round trip: median {lat["median"]:.3f} ms, p99 '
                  f'{lat["p99"]:.3f} ms, max {lat["max"]:.3f} ms')
            print(cpu_table(runj))
        for record in (False, True):
            for layout in layouts:
                got = {c: median([r['plant_summary']['steps_per_s'] for r in runs])
                       for (rec, c, lay), runs in results.items()
                       if rec == record and lay == layout}
                if 'auto' in got and 'off' in got:
                    same = not results[(record, 'auto', layout)][0].get('cpu_affinity')
                    verdict = ('the same placement (auto pins nothing in lockstep): the '
                               'difference is run-to-run noise' if same else
                               'not slower' if got['auto'] >= got['off'] else 'SLOWER')
                    print(f'default placement (auto), {layout}, {"with" if record else "without"}'
                          f' the recorder: {got["auto"]:.0f} vs --cpus off {got["off"]:.0f} '
                          f'steps/s: {verdict}')
        for layout, target in (('composed', 1.0), ('composed-loop', 1.0),
                               ('composed-intra-off', None), ('composed-loop-intra-off', None),
                               ('separate', None)):
            key = (True, placements[0], layout)
            if key in results:
                ratio = median([r['plant_summary']['steps_per_s'] for r in results[key]])
                ratio /= floor
                said = (f' (target >= {100 * target:.0f} %): '
                        f'{"met" if ratio >= target else "NOT met"}' if target else '')
                print(f'lockstep {layout} with the recorder, --cpus {placements[0]}: '
                      f'{100 * ratio:.0f} % of the 2-process rclpy floor{said}')
        print_summary(results, floor)
        if skeleton:
            print_topology(results, skeleton, floor, placements[0])
    for rt_layout in ([] if args.skip_realtime else
                      [x for x in args.realtime_layouts.split(';') if x]):
        # With --realtime-record the bag is the observer (a Python probe at normal priority next
        # to four SCHED_FIFO processes was starved, and the reliable writers' repairs for it
        # then took most of the CPU).
        probe = None if args.realtime_record else Probe()
        try:
            runj = run(scen(args.realtime_duration, 'realtime'), tmp / f'realtime_{rt_layout}',
                       'realtime', probe, record=args.realtime_record, cpus=args.cpus,
                       layout=rt_layout)
            time.sleep(1.0)
            s = runj['plant_summary']
            published = s['published']
            print(f'realtime {rt_layout} ({args.realtime_duration:g} s, {s["samples"]} '
                  f'sample periods, '
                  f'{"with" if args.realtime_record else "without"} the recorder; CPUs '
                  f'{runj.get("cpu_affinity") or "not pinned"}):')
            print(f'    ticks on time: {s["ticks_on_time_pct"]:.2f} % ({s["ticks_missed"]} '
                  f'periods skipped by the timer); commands late (not there at the next '
                  f'tick): {s["commands_late"]}')
            late = s.get('tick_late_ms') or {}
            if late.get('median') is not None:
                print(f'    tick lateness (timer callback after the due time): median '
                      f'{late["median"]:.3f} ms, p99 {late["p99"]:.3f} ms, max '
                      f'{late["max"]:.3f} ms; skips (sample, periods): '
                      f'{s.get("skips", [])[:12]}')
            lat = s['latency_ms']
            print(f'    state->command latency: median {lat["median"]:.3f} ms, p99 '
                  f'{lat["p99"]:.3f} ms, max {lat["max"]:.3f} ms')
            if probe is not None:
                print(f'    messages lost per topic (published states: {published}; observer '
                      'in this process):')
                for topic in SAMPLE_TOPICS:
                    got = len({int(r[0]) for r in probe.rows[topic]})
                    print(f'      {topic:<26} received {got:6d}  lost {published - got}')
            if args.realtime_record:
                import yaml
                meta = yaml.safe_load((Path(runj['out']) / 'bag' / 'metadata.yaml').read_text())
                counts = {t['topic_metadata']['name']: t['message_count'] for t in
                          meta['rosbag2_bagfile_information']['topics_with_message_count']}
                print(f'    messages lost per topic (published states: {published}; the bag):')
                for t in (topics.STATE, topics.COMMAND, topics.DETECTOR_STATUS,
                          topics.RESIDUAL):
                    print(f'      {t:<26} recorded {counts.get(t, 0):6d}  lost '
                          f'{published - counts.get(t, 0)}')
                # on change, not per sample: expected once at the start + once per transition
                flags = fault_flag_expected(Path(runj['out']) / 'bag')
                got = counts.get(topics.FAULT_FLAG, 0)
                print(f'      {topics.FAULT_FLAG:<26} recorded {got:6d}  lost {flags - got} '
                      f'(on change: expected {flags} = 1 + I_m transitions in the recorded '
                      'detector_status)')
            print(f'      {topics.COMMAND + " (at the plant)":<26} received '
                  f'{s["commands_received"]:6d}  lost {published - s["commands_received"]}')
            print(cpu_table(runj))
        finally:
            if probe is not None:
                probe.close()
    print(f'(run directories under {tmp})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
