"""Share of "no decision" of the realtime detector, on a quiet and on a loaded host.

    .venv/bin/python benchmarks/bench_no_decision.py [--loads 0,2] [--runs 2]
        [--duration 8] [--scenario config/scenarios/fault_free.yaml] [--json OUT]

For each ``--loads`` item n: ``--runs`` realtime ``hydro-ftc run`` of the scenario
(``sim.duration_s`` = ``--duration``, recorder on, a domain of its own) while n busy processes
(``while 1: pass``, ``test/graph_support.CompetingLoad``, the load of the stall tests) compete
for the cores. From each run's bag (``hydro_ftc.analysis.trace_from_bag.load_run``, the
detector's own per-sample ``no_decision`` field of /hydro/detector_status,
:func:`hydro_ftc.core.engine.outside_envelope` plus the hold-off ``detector.gap_holdoff_s``) and
its run.json:

* ``no_decision_pct``: samples the detector published with ``no_decision`` = 1, in % of the
  samples it published (a sample it never received is not counted either way);
* ``outside_envelope``: samples outside the loop's design envelope (gap before it, fail-safe
  held, command more than one period late; the detector's ``samples_outside_envelope``), i.e.
  the events that start a hold-off;
* ``failsafe_samples``, ``ticks_missed`` (plant), ``samples_missing`` (detector);
* ``alarm``: whether I_m ever rose (a fault-free scenario: a false alarm), and when;
* ``loadavg_1min`` at the end of the run (the machine is shared: other sessions add load).

Prints one line per run and the median per load. A benchmark: nothing is asserted.
"""
import argparse
import json
import os
import statistics
import sys
import tempfile
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'test'))

from graph_support import CompetingLoad, finish, launch, write_scenario  # noqa: E402

from hydro_ftc.graph_env import allocate_domain  # noqa: E402


def one_run(scenario, duration_s, load, tmp):
    from hydro_ftc.analysis.trace_from_bag import load_run
    scen = write_scenario(tmp / 'scen.yaml', str(Path(scenario).resolve()),
                          {'sim.duration_s': duration_s})
    lease = allocate_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(lease.domain_id))
    out = tmp / 'run'
    try:
        with CompetingLoad(load):
            code, _, err = finish(launch(scen, out, '--mode', 'realtime', observers='',
                                         env=env, record=True))
            loadavg = os.getloadavg()[0]
    finally:
        lease.release()
    run = json.loads((out / 'run.json').read_text())
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        bag = load_run(out, keep_trace=True, plot_points=None)
    trace = bag.trace
    nd = trace['no_decision']
    published = int((nd == nd).sum())  # NaN where the detector published nothing
    det = run['node_summaries'].get('detector') or {}
    plant = run['plant_summary'] or {}
    i_m = trace['i_m'] > 0.5
    first = float(trace['t_s'][i_m.argmax()]) if i_m.any() else None
    return {'load': load, 'exit_code': code, 'samples': len(nd), 'published': published,
            'no_decision_pct': 100.0 * float((nd > 0.5).sum()) / max(published, 1),
            'outside_envelope': det.get('samples_outside_envelope'),
            'samples_missing': det.get('samples_missing'),
            'failsafe_samples': plant.get('failsafe_samples'),
            'ticks_missed': plant.get('ticks_missed'),
            'alarm': bool(i_m.any()), 'first_alarm_s': first,
            'loadavg_1min': round(loadavg, 2),
            'stderr_tail': err[-400:] if code not in (0, 3) else ''}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--loads', default='0,2', help='busy processes per series, comma-separated')
    ap.add_argument('--runs', type=int, default=2)
    ap.add_argument('--duration', type=float, default=8.0, help='sim.duration_s of each run')
    ap.add_argument('--scenario', default=str(ROOT / 'config/scenarios/fault_free.yaml'))
    ap.add_argument('--json', help='write every run as JSON here')
    args = ap.parse_args(argv)
    results = []
    for load in [int(x) for x in args.loads.split(',') if x.strip()]:
        for i in range(args.runs):
            with tempfile.TemporaryDirectory(prefix='hydro_nd_') as tmp:
                r = one_run(args.scenario, args.duration, load, Path(tmp))
            results.append(r)
            print(f'load {load} run {i + 1}: no decision {r["no_decision_pct"]:.1f} % of '
                  f'{r["published"]} samples; outside envelope {r["outside_envelope"]}; '
                  f'fail-safe {r["failsafe_samples"]}; ticks missed {r["ticks_missed"]}; '
                  f'missing {r["samples_missing"]}; alarm {r["first_alarm_s"]}; '
                  f'loadavg {r["loadavg_1min"]}; exit {r["exit_code"]} {r["stderr_tail"]}',
                  flush=True)
    for load in sorted({r['load'] for r in results}):
        rs = [r for r in results if r['load'] == load]
        print(f'load {load}: median no decision '
              f'{statistics.median(r["no_decision_pct"] for r in rs):.1f} % '
              f'({len(rs)} runs), false alarms {sum(r["alarm"] for r in rs)}')
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
