"""``hydro-ftc campaign SPEC.yaml [--workers N | --scheduler ADDRESS] [--out DIR]``.

Runs every scenario of a campaign spec (docs/campaigns.md) not yet in ``DIR/results.csv``,
then writes ``DIR/results.schema.json``, ``DIR/figures/*.png``, ``DIR/summary.json`` and
``DIR/report.html``. Interrupt with Ctrl-C and rerun the same command to resume.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

from ..core.params import ParameterError
from ..index_page import announce, write_campaign_index
from ..output import EXIT_OUTPUT, WRITE_ERRNOS, OutputError, check_workdir, write_error
from .spec import load_spec
from .table import RESULTS, SCHEMA, TableMismatch

WORK_ENTRIES = (RESULTS, SCHEMA, 'results.parquet', 'summary.json', 'campaign.json',
                'spec.yaml', 'report.html', 'report.md', 'figures')
"""What a campaign keeps in --out (checked for links; what --overwrite removes)."""

PROG = 'hydro-ftc campaign'


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=(
        'Monte Carlo campaign of a spec (docs/campaigns.md): runs every scenario not yet in '
        '--out/results.csv, then the schema, figures, summary and report; Ctrl-C and the same '
        'command again resumes'))
    ap.add_argument('spec', help='campaign spec YAML (config/campaigns/*.yaml)')
    eng = ap.add_mutually_exclusive_group()
    eng.add_argument('--workers', type=int, default=1,
                     help='processes on this machine (default 1: in this process)')
    eng.add_argument('--scheduler', metavar='ADDRESS',
                     help='Dask distributed scheduler, e.g. tcp://127.0.0.1:8786 (workers '
                          'need hydro_ftc installed)')
    ap.add_argument('--out', help='output directory (default out/campaigns/<name>)')
    ap.add_argument('--overwrite', '--force', action='store_true', dest='overwrite',
                    help='discard the table, summary, report and figures of an earlier '
                         'campaign in --out (another spec\'s too) instead of refusing or '
                         'resuming; nothing else there is touched')
    ap.add_argument('--no-report', action='store_true', help='table only, no figures/report')
    ap.add_argument('--core', choices=('batch', 'reference'), default=None,
                    help='batch: hydro_ftc.core.batch.simulate_batch (default); reference: one '
                         'simulate() per scenario (the equality check)')
    ap.add_argument('--quiet', action='store_true', help='no progress line')
    ap.add_argument('--dry-run', action='store_true',
                    help='only say how many runs the spec makes (and whether they fit) and '
                         'estimate their time from throughput measured on the 2-vCPU '
                         'development VM; run nothing')
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.workers < 1:
        print(f'{PROG}: --workers {args.workers}: must be >= 1', file=sys.stderr)
        return 2
    from .expand import check_run_count, count_runs
    try:
        spec = load_spec(args.spec)
        n_runs = check_run_count(spec)   # before anything is expanded (memory)
    except ParameterError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 2
    print(f'{PROG}: {spec.name}: {n_runs:,} runs ({count_runs(spec)[1]})', file=sys.stderr)
    if args.dry_run:
        from .estimate import estimate_text
        from .expand import scenario_seconds
        from .runner import compile_notice, default_core
        core = args.core or default_core()
        cold = core == 'batch' and (compile_notice(core) or '').startswith('compiling')
        print(f'{PROG}: {spec.name}: ' + estimate_text(
            scenario_seconds(spec), args.workers, args.scheduler, core, cold), file=sys.stderr)
        return 0
    out = Path(args.out or Path('out') / 'campaigns' / spec.name)
    try:
        check_workdir(out, inputs=[args.spec, spec.base], entries=WORK_ENTRIES)
    except OutputError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return EXIT_OUTPUT
    if args.overwrite:
        for name in WORK_ENTRIES:
            if (out / name).is_dir() and not (out / name).is_symlink():
                shutil.rmtree(out / name)
            elif os.path.lexists(out / name):
                os.remove(out / name)
    from .runner import CampaignInterrupted, run_campaign
    try:
        summary = run_campaign(spec, out, workers=args.workers, scheduler=args.scheduler,
                               progress=None if args.quiet else sys.stderr,
                               report=not args.no_report, core=args.core)
    except (ParameterError, TableMismatch) as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 2
    except CampaignInterrupted as exc:
        print(f'{PROG}: {exc} (table: {out / RESULTS})', file=sys.stderr)
        return 130
    except OutputError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return EXIT_OUTPUT
    except OSError as exc:
        if exc.errno in WRITE_ERRNOS:  # the table or report could not be written: say where
            print(f'{PROG}: {write_error(out, exc)} (a resumed run keeps the rows already '
                  f'in {out / RESULTS})', file=sys.stderr)
            return EXIT_OUTPUT
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 1
    except (RuntimeError, ValueError) as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 1
    print(f'{PROG}: {summary["runs"]} runs ({summary["new_runs"]} new) in '
          f'{summary["wall_s"]:.1f} s; table {out / RESULTS}'
          + (f'; report {summary["report"]}' if 'report' in summary else ''), file=sys.stderr)
    done = [f'{summary["runs"]} runs ({summary["new_runs"]} new in this session)']
    announce(lambda d: write_campaign_index(d, spec.name, done), out,
             lambda text: print(f'{PROG}: {text}', file=sys.stderr))
    return 0


if __name__ == '__main__':
    sys.exit(main())
