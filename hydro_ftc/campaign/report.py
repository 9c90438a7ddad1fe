"""``DIR/report.html`` of a campaign: the summary per condition, the per-level table, the
figures of :mod:`hydro_ftc.campaign.figures`, written by
:func:`hydro_ftc.analysis.plots.write_report`
(the run report's writer)."""
from __future__ import annotations

import json
from pathlib import Path

from ..analysis import plots
from .figures import conditions, label, level_table, make_figures
from .table import read_table


def write_campaign_report(out_dir, spec, summary=None):
    """Figures into ``DIR/figures``, ``DIR/summary.json`` and ``DIR/report.html``."""
    out = Path(out_dir)
    _, rows = read_table(out)
    varied = figure_keys(spec)
    base = spec.base_scenario().flat()
    fig = spec.figures
    paths, notes, per_cond = make_figures(rows, varied, base, fig, out / 'figures')
    levels = []
    for cond, rs in conditions(rows, varied).items():
        for e in level_table(rs, fig):
            levels.append({'condition': label(cond), **e})
    (out / 'summary.json').write_text(json.dumps(
        {'figures': fig, 'conditions': per_cond, 'levels': levels}, indent=1) + '\n')
    faulty = [r for r in rows if r.get('faulty')]
    overview = {'runs': len(rows), 'faulty runs': len(faulty),
                'fault-free runs': len(rows) - len(faulty),
                'detected (faulty)': sum(bool(r.get('detected')) for r in faulty),
                'with a false alarm': sum(bool(r.get('false_alarm')) for r in rows),
                'repetitions': spec.repetitions, 'seed': spec.seed,
                'varied': ', '.join(spec.varied_keys) or '-', 'spec_sha256': spec.digest()[:16]}
    if summary:
        overview.update({k: summary[k] for k in ('engine', 'workers', 'new_runs', 'wall_s',
                                                 'scenario_seconds_per_s') if k in summary})
    sections = [('Smallest detectable leak per condition', per_cond or 'no runs'),
                ('Per leak level', levels or 'no faulty runs'),
                ('Definitions', _definitions(fig))]
    if notes:
        sections.append(('Figures not drawn', '\n'.join(notes)))
    return plots.write_report(out, f'hydro_ftc campaign: {spec.name}', {'campaign': overview},
                              paths, sections)


def figure_keys(spec):
    """The varied keys the figures group by: a point's ``label`` stands for its keys."""
    if not any('label' in p for p in spec.points):
        return list(spec.varied_keys)
    point_keys = {k for p in spec.points for k in p}
    return ['label'] + [k for k in spec.varied_keys if k not in point_keys]


def _definitions(fig):
    return (f'P_D: share of a leak level\'s runs first alarmed at or after T_f and within '
            f'{fig["detection_within_s"]:g} s of it.\n'
            f'P_FA: share of a condition\'s runs with I_m = 1 before T_f (fault-free: at all).\n'
            f'false alarms per hour: such runs / summed pre-fault hours (the alarm latches: '
            f'a lower bound).\n'
            f'smallest leak: smallest level leak ({fig["leak"]}) with P_D >= '
            f'{fig["probability"]:g} there and at every larger leak, for a condition with '
            f'P_FA <= {fig["false_alarm_max"]:g}.\n'
            f'Table columns, types and units: results.schema.json.')
