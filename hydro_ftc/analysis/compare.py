"""``hydro-ftc compare BAG_A BAG_B [--out DIR] [--labels A,B]``.

Rebuilds both traces (:func:`hydro_ftc.analysis.trace_from_bag.load_run`) and writes into DIR
(default ``compare_<a>_<b>`` beside the first run): ``metrics.json`` ({label: metrics with
timing}), overlaid figures (tracking, input; detection/theta/leakage per run) and
``report.md`` / ``report.html`` with the side-by-side metrics table. Labels default to the
runs' controllers (NRC, FTC), made unique with the run names if they coincide.
"""
from __future__ import annotations

import argparse
import sys
from typing import Any
from pathlib import Path

from ..core.params import ParameterError
from ..output import EXIT_OUTPUT, publish_report
from .analyze import (OUTPUT_ENTRIES, analysis_metrics, run_label, timing_heading, timing_rows,
                      verdict_of,
                      write_json)
from .verdict import compare_verdict
from .trace_from_bag import BagContentError, load_run


def _slug(label: Any) -> str:
    import re
    return re.sub(r'[^A-Za-z0-9]+', '_', str(label)).strip('_').lower() or 'run'


def _labels(runs: list, given: str | None) -> list[str]:
    if given:
        labels = [s.strip() for s in given.split(',')]
        if len(labels) != len(runs) or len(set(labels)) != len(labels):
            raise ValueError(f'--labels needs {len(runs)} distinct names')
        return labels
    labels = [run_label(r) for r in runs]
    if len(set(labels)) != len(labels):
        labels = [f'{lb} {r.scenario.name}' for lb, r in zip(labels, runs)]
    if len(set(labels)) != len(labels):
        labels = [f'{lb} #{i + 1}' for i, lb in enumerate(labels)]
    return labels


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='hydro-ftc compare',
                                 description='compare two recorded runs (e.g. NRC vs FTC)')
    ap.add_argument('bag_a')
    ap.add_argument('bag_b')
    ap.add_argument('--out', default=None, help='output directory')
    ap.add_argument('--labels', default=None, help='comma-separated labels of the two runs')
    ap.add_argument('--no-plots', action='store_true')
    ap.add_argument('--force', action='store_true',
                    help='replace the files of an earlier comparison in --out (metrics.json, '
                         'report.*, the figures); nothing else there is touched')
    return ap


def main(argv: list[str] | None = None) -> int:
    """Compare two bags; return the exit code."""
    args = _parser().parse_args(argv)
    try:
        points = None if args.no_plots else 2000
        runs = [load_run(args.bag_a, plot_points=points), load_run(args.bag_b, plot_points=points)]
        labels = _labels(runs, args.labels)
    except (FileNotFoundError, ParameterError, BagContentError, ValueError) as exc:
        print(f'hydro-ftc compare: {exc}', file=sys.stderr)
        return 2
    if args.out:
        out = Path(args.out)
    else:
        first = Path(args.bag_a).resolve()
        base = first.parent.parent if first.name == 'bag' else first.parent
        out = base / f'compare_{_slug(runs[0].scenario.name)}_{_slug(runs[1].scenario.name)}'
    stage = publish_report('hydro-ftc compare', out,
                           lambda d: _write_outputs(args, runs, labels, d),
                           [args.bag_a, args.bag_b], args.force, OUTPUT_ENTRIES)
    return EXIT_OUTPUT if stage is None else 0


def _write_outputs(args: argparse.Namespace, runs: list, labels: list[str], out: Path
                   ) -> Path | None:
    """metrics.json, figures and report of the comparison into ``out`` (staged)."""
    report = None
    metrics = {lb: analysis_metrics(r) for lb, r in zip(labels, runs)}
    write_json(out / 'metrics.json', metrics)
    line = compare_verdict(labels[0], metrics[labels[0]], labels[1], metrics[labels[1]])
    verdict = {'Comparison': [line]}
    print(line, file=sys.stderr)
    for lb, r in zip(labels, runs):
        m = metrics[lb]
        verdict[lb] = verdict_of(r, m)
        print(f'{lb}:', file=sys.stderr)
        for s in verdict[lb]:
            print(f'  {s}', file=sys.stderr)
        for w in m['warnings']:
            print(f'warning ({lb}): {w}', file=sys.stderr)
    if not args.no_plots:
        from . import plots
        title = ' vs '.join(labels)
        figures = plots.plot_run({lb: r.plot_trace for lb, r in zip(labels, runs)}, out, title,
                                 runs[0].onset_s, detections={
                                     lb: metrics[lb].get('first_detection_s') for lb in labels})
        core = {lb: {k: v for k, v in m.items()
                     if k not in ('timing', 'fault_flag_transitions', 'warnings')}
                for lb, m in metrics.items()}
        sections: list[tuple[str, Any]] = []  # (heading, text or table rows)
        for lb, r in zip(labels, runs):
            if r.warnings:
                sections.append((f'Warnings: {lb}', '\n'.join(r.warnings)))
        sections += [(f'{timing_heading(r.timing)}: {lb}', timing_rows(r.timing))
                     for lb, r in zip(labels, runs)]
        report = plots.write_report(out, f'hydro_ftc compare: {title}', core, figures,
                                    sections, verdict=verdict, difference=True)
    return report


if __name__ == '__main__':
    sys.exit(main())
