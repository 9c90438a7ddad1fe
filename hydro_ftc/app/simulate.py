"""``hydro-ftc simulate SCENARIO.yaml [--controller nrc|ftc] [--out DIR] [--set KEY=VALUE]``.

Offline simulation (no ROS) of a scenario with the core library. Writes ``DIR/metrics.json``
and ``DIR/trace.parquet`` (the selected controller; one row per sample, the columns of
``hydro-ftc bag export``), the paper's figures as PNG and a report. Without ``--controller``
both controllers run (FTC is the primary, NRC the comparison of Figures 4, 8, in
``metrics_nrc.json`` and ``trace_nrc.parquet``).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from ..core.metrics import TRACE_FIELDS
from ..core.params import (ParameterError, check_trace_memory, load_scenario, parse_assignment,
                     scenario_warnings)
from ..core.simulator import simulate
from ..output import EXIT_OUTPUT, publish_report
from .hints import HintingParser, check_scenario_path


def _parser() -> HintingParser:
    ap = HintingParser(prog='hydro-ftc simulate', description=(
        'offline simulation (no ROS) of a scenario: metrics.json, the paper\'s figures and a '
        'report in --out; without --controller both FTC and NRC run (Figures 4, 8)'))
    ap.add_argument('scenario', help='scenario YAML (ros__parameters form)')
    ap.add_argument('--controller', choices=('nrc', 'ftc'),
                    help='run only this controller (default: FTC and NRC for comparison)')
    ap.add_argument('--out', default=None, help='output directory (default out/<scenario>)')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='override a parameter, e.g. --set detector.persistence_s=0.005')
    ap.add_argument('--no-plots', action='store_true',
                    help='write metrics.json and the trace only (no figures, no report)')
    ap.add_argument('--force', action='store_true',
                    help='replace the files of an earlier simulation in --out (metrics*.json, '
                         'trace*.parquet, report.*, the figures); nothing else there is touched')
    return ap


def _jsonable(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items()}


def main(argv: list[str] | None = None) -> int:
    """Run the simulation; return the process exit code."""
    args = _parser().parse_args(argv)
    try:
        overrides = dict(parse_assignment(a) for a in args.set)
        if args.controller:
            overrides['design.controller'] = args.controller
        # the file as given (what `hydro-ftc run` would run) is validated first: a bad
        # design.controller in it is an error, not silently replaced by 'ftc' and 'nrc'
        load_scenario(check_scenario_path(args.scenario), overrides)
        controllers = [args.controller] if args.controller else ['ftc', 'nrc']
        scenarios = {c: load_scenario(args.scenario, {**overrides, 'design.controller': c})
                     for c in controllers}
        # every controller's trace is held until the figures are drawn
        size_keys = {'sim.duration_s', 'sim.control_period_s'} & set(overrides)
        check_trace_memory(scenarios[controllers[0]], fields=len(TRACE_FIELDS),
                           copies=len(controllers),
                           source='--set' if size_keys else None)
    except ParameterError as exc:
        print(f'hydro-ftc simulate: {exc}', file=sys.stderr)
        return 2
    warned = []
    for scen in scenarios.values():
        warned += [w for w in scenario_warnings(scen) if w not in warned]
    for w in warned:
        print(f'hydro-ftc simulate: warning: {w}', file=sys.stderr)
    primary = controllers[0]
    out = Path(args.out or Path('out') / scenarios[primary].name)
    entries = (['metrics.json', 'trace.parquet'] + [f'metrics_{c}.json' for c in controllers[1:]]
               + [f'trace_{c}.parquet' for c in controllers[1:]]
               + ([] if args.no_plots else ['report.html', 'report.md']))
    stage = publish_report('hydro-ftc simulate', out,
                           lambda d: _simulate(args, scenarios, controllers, d),
                           [args.scenario], args.force, entries)
    if stage is None:
        return EXIT_OUTPUT
    print(f'trace: {stage.out / "trace.parquet"}', file=sys.stderr)
    return 0


def _simulate(args: Any, scenarios: dict, controllers: list[str], out: Path) -> Path | None:
    """Run each controller, write metrics, figures and report into ``out`` (staged); return
    the report's path (None with --no-plots)."""
    primary, report = controllers[0], None
    traces, metrics = {}, {}
    for c, scen in scenarios.items():
        print(f'simulating {scen.name} with {c.upper()} ({scen.sim.duration_s:g} s) ...',
              file=sys.stderr)
        traces[c.upper()], metrics[c.upper()] = simulate(scen)
        m = metrics[c.upper()]
        print(f'  first detection {m["first_detection_s"]} s, theta_hat {m["theta_hat_final"]:.4g}'
              f' (C_t {m["ct_true"]:.4g}), wall {m["wall_seconds"]:.2f} s', file=sys.stderr)
    (out / 'metrics.json').write_text(json.dumps(_jsonable(metrics[primary.upper()]), indent=2))
    for c in controllers[1:]:
        (out / f'metrics_{c}.json').write_text(json.dumps(_jsonable(metrics[c.upper()]), indent=2))
    from ..analysis.export import write_trace
    for i, c in enumerate(controllers):
        write_trace(traces[c.upper()], out / ('trace.parquet' if i == 0 else f'trace_{c}.parquet'))
    if not args.no_plots:
        from ..analysis import plots
        from ..analysis.verdict import (compare_verdict, false_alarm_rises, fault_episodes,
                                         run_verdict)
        figures = plots.plot_run(traces, out, f'{scenarios[primary].name}')
        verdict = {}
        if 'NRC' in metrics and 'FTC' in metrics:
            verdict['Comparison'] = [compare_verdict('NRC', metrics['NRC'], 'FTC',
                                                     metrics['FTC'])]
        for c, scen in scenarios.items():
            m, tr = metrics[c.upper()], traces[c.upper()]
            rises, _ = false_alarm_rises(tr['t_s'], tr['i_m'] > 0.5, fault_episodes(m))
            f = scen.fault
            verdict[c.upper()] = run_verdict(m, c, (f.ct, f.mu, f.t_f_s), rises)
        # the report's columns: the baseline (NRC) first, the compared run (FTC) second, so
        # the difference column reads FTC - NRC, as `compare NRC_BAG FTC_BAG` does
        shown = ({'NRC': metrics['NRC'], 'FTC': metrics['FTC']} if len(metrics) == 2
                 else metrics)
        report = plots.write_report(out, f'hydro_ftc simulate: {scenarios[primary].name}',
                                    shown, figures, verdict=verdict,
                                    difference=len(metrics) == 2)
    return report


if __name__ == '__main__':
    sys.exit(main())
