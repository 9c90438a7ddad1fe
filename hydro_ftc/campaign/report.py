"""``DIR/report.html`` of a campaign, written by :func:`hydro_ftc.analysis.plots.write_report`
(the run report's writer): first the result in words (per condition the smallest detectable
leak with its 95 % interval and the false alarms with their exposure and 95 % upper bound),
then the figures of :mod:`hydro_ftc.campaign.figures` with captions (their numbers:
:mod:`hydro_ftc.campaign.statistics`), then the tables (per
condition, per leak level) and the definitions."""
from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

from ..analysis import plots
from .figures import make_figures
from .statistics import (class_table, conditions, fa_text, false_alarm_stats, label, leak_run,
                         leak_text, level_table, smallest_leak)
from . import isolation_report
from .table import read_table

if TYPE_CHECKING:
    from .spec import Spec


def write_campaign_report(out_dir: str | Path, spec: Spec, summary: dict | None = None,
                          verdict_head: Sequence[str] = (), sections_head: Sequence = (),
                          figures_head: Sequence = (), condition_verdicts: bool = True
                          ) -> Path:
    """Figures into ``DIR/figures``, ``DIR/summary.json`` and ``DIR/report.html``.

    ``verdict_head`` (sentences), ``sections_head`` (``(heading, content)``, shown right after
    the verdict) and ``figures_head`` (``(path, caption)``) go first (the design-threshold
    choice, its ranked evidence and its ROC curve); ``condition_verdicts=False`` leaves out
    the verdict's sentence per condition (design-threshold: one per candidate setting)."""
    out = Path(out_dir)
    _, rows = read_table(out)
    varied = figure_keys(spec)
    base = spec.base_scenario().flat()
    fig = spec.figures
    made, notes, per_cond = make_figures(rows, varied, base, fig, out / 'figures')
    paths: list[Path | tuple[Path, str]] = list(figures_head) + list(made)  # (path, caption)
    iso_rates = isolation_report.rates(rows)          # issue 17: isolation figures
    cm_path = isolation_report.draw_confusion(rows, out / 'figures' / 'confusion.png', spec.name)
    if cm_path is not None:
        paths = paths + [cm_path]
    levels = []
    for cond, rs in conditions(rows, varied).items():
        for e in level_table(rs, fig):
            levels.append({'condition': label(cond), **e})
    classes = class_table(rows, fig)
    (out / 'summary.json').write_text(json.dumps(
        {'figures': fig, 'conditions': per_cond, 'levels': levels, 'classes': classes,
         'isolation': {'rates': iso_rates, 'confusion': isolation_report.confusion(rows)}},
        indent=1) + '\n')
    faulty = [r for r in rows if r.get('faulty')]
    overview = {'runs': len(rows), 'faulty runs': len(faulty),
                'fault-free runs': len(rows) - len(faulty),
                'detected (faulty)': sum(bool(r.get('detected')) for r in faulty),
                'with a false alarm': sum(bool(r.get('false_alarm')) for r in rows),
                'repetitions': spec.repetitions, 'seed': spec.seed,
                'varied': ', '.join(spec.varied_keys) or '-', 'spec_sha256': spec.digest()[:16]}
    if summary:
        names = {'engine': 'engine', 'workers': 'workers', 'sessions': 'sessions (runs of '
                 'the command, resumed ones included)', 'new_runs': 'new runs this session',
                 'wall_s': 'wall time of this session (s)',
                 'wall_s_total': 'wall time of all sessions (s)',
                 'scenario_seconds_per_s': 'simulated s per wall s (this session)'}
        overview.update({label: summary[k] for k, label in names.items() if k in summary})
    sections = [('Smallest detectable leak per condition',
                 readable_table(per_cond) or 'no runs'),
                ('Per leak level', readable_table(levels) or 'no internal-leak runs'),
                ('Per fault class (plant truth)', readable_table(classes) or 'no faulty runs'),
                ('Definitions', _definitions(fig))]
    if cm_path is not None:
        sections.append(('Fault isolation (docs/isolation.md)',
                         '\n'.join(isolation_report.rate_lines(iso_rates))))
    if notes:
        sections.append(('Figures not drawn', '\n'.join(notes)))
    verdict = list(verdict_head) + (verdict_lines(rows, varied, fig) if condition_verdicts
                                    else [])
    return plots.write_report(out, f'hydro_ftc campaign: {spec.name}', {'campaign': overview},
                              paths, sections, verdict=verdict, lead_sections=sections_head)


def verdict_lines(rows: list[dict], varied: Sequence[str], fig: dict) -> list[str]:
    """The campaign's result in words: one sentence per condition."""
    within = f'{fig["detection_within_s"]:g} s'
    out = [f'{len(rows)} runs. Smallest detectable leak = the leak at which P_D within {within} '
           f'reaches {fig["probability"]:g} and stays there (interpolated between the leak '
           f'levels, 95 % interval); false alarms with the hours at risk and the 95 % upper '
           f'bound of their rate.']
    for cond, rs in conditions(rows, varied).items():
        fa = false_alarm_stats(rs)
        ok = fa['P_FA'] is not None and fa['P_FA'] <= fig['false_alarm_max'] + 1e-12
        best = smallest_leak(level_table(rs, fig), fig['probability'])
        faulty = [r for r in rs if r.get('faulty')]
        if not faulty:
            leak = 'no faulty runs'
        elif not any(leak_run(r) for r in faulty):
            leak = '; '.join(
                f'{e["fault_class"]}: detected within {within} in {e["detected_within"]} of '
                f'{e["runs"]} runs, isolated right in {e["isolated_right"]}'
                for e in class_table(faulty, fig))
        elif not ok:
            leak = (f'P_FA {fa["P_FA"]:.2g} > {fig["false_alarm_max"]:g}: no detectable leak '
                    f'stated')
        else:
            leak = f'smallest detectable leak {leak_text(best)}'
            if best is not None and best['median_delay_s'] is not None:
                leak += (f', median delay {best["median_delay_s"]:.2f} s at the next level '
                         f'({best["grid_leak_lpm"]:.3g} L/min)')
        out.append(f'{label(cond)}: {leak}; {fa_text(fa)}.')
    return out


COLUMN_NAMES = {
    'condition': 'condition', 'runs': 'runs', 'runs_per_level': 'runs per leak level',
    'P_FA': 'P_FA (share of runs with a false alarm)', 'P_FA_upper95': 'P_FA, 95 % upper bound',
    'false_alarms': 'runs with a false alarm', 'exposure_h': 'hours at risk (h)',
    'false_alarms_per_h': 'false alarms (1/h)',
    'false_alarms_per_h_upper95': 'false alarms, 95 % upper bound (1/h)',
    'fa_ok': 'P_FA admissible', 'smallest_leak_lpm': 'smallest detectable leak (L/min)',
    'smallest_leak_lo_lpm': 'its 95 % interval, low (L/min)',
    'smallest_leak_hi_lpm': 'its 95 % interval, high (L/min)',
    'smallest_leak_where': 'where (in / below / above the grid)',
    'grid_level_leak_lpm': 'next grid level (L/min)', 'at_ct': 'C_t there (m³/(s·√Pa))',
    'median_delay_s_there': 'median detection delay there (s)',
    'ct': 'C_t (m³/(s·√Pa))', 'leak_lpm': 'leak (L/min, median peak fault flow)',
    'detected_within': 'detected within the window', 'p_detect_within': 'P_D within the window',
    'p_detect_within_lo': 'P_D, 95 % low', 'p_detect_within_hi': 'P_D, 95 % high',
    'p_detect_any': 'P_D at all', 'p_false_alarm': 'P_FA',
    'median_delay_s': 'median detection delay (s)', 'fault_class': 'fault class',
    'isolated_right': 'isolated right', 'isolated_wrong': 'isolated wrong',
    'undecided': 'isolation undecided (none or unknown)',
    'median_onset_to_isolation_s': 'median onset to right isolation (s)'}
"""The report's column names (with units) of the per-condition and per-level tables;
summary.json keeps the keys."""


def readable_table(rows: list[dict]) -> list[dict]:
    """``rows`` with :data:`COLUMN_NAMES` as keys (unknown keys kept) and C_t to 3 significant
    digits (two levels 1.15e-08 and 1.2e-08 no longer read as one)."""
    out = []
    for row in rows:
        out.append({COLUMN_NAMES.get(k, k): (f'{v:.3g}' if k in ('ct', 'at_ct')
                                             and isinstance(v, float) else v)
                    for k, v in row.items()})
    return out


def figure_keys(spec: Spec) -> list[str]:
    """The varied keys the figures group by: a point's ``label`` stands for its keys."""
    if not any('label' in p for p in spec.points):
        return list(spec.varied_keys)
    point_keys = {k for p in spec.points for k in p}
    return ['label'] + [k for k in spec.varied_keys if k not in point_keys]


def _definitions(fig: dict) -> str:
    return (f'P_D: share of a leak level\'s runs first alarmed at or after T_f and within '
            f'{fig["detection_within_s"]:g} s of it.\n'
            f'P_D interval: exact (Clopper-Pearson) 95 % interval of the level\'s runs.\n'
            f'Leak levels: the internal-leak runs; per fault class: the faulty runs of each '
            f'true class (a detection of a real fault is a detection whatever its class), '
            f'with the isolation verdict of their fault episode (right / wrong / undecided).\n'
            f'P_FA: share of a condition\'s runs with a false alarm (I_m = 1 with no fault in '
            f'force); P_FA_upper95 its one-sided 95 % upper bound.\n'
            f'false alarms per hour: runs with a false alarm / the hours at risk '
            f'(per run the fault-free time up to its first false alarm: the alarm latches); '
            f'upper95: the one-sided 95 % Poisson bound (0 in T h: 2.996 / T).\n'
            f'smallest leak: the leak ({fig["leak"]}) at which P_D reaches '
            f'{fig["probability"]:g} and stays there at every larger level, interpolated in '
            f'log(leak) between the bracketing levels; its interval is the same crossing of the '
            f'upper and the lower bound of each level\'s P_D (above the grid: the runs cannot '
            f'show P_D >= {fig["probability"]:g} at 95 %); only for a condition with P_FA <= '
            f'{fig["false_alarm_max"]:g}. grid_level_leak_lpm: the first level at or above it.\n'
            f'Table columns, types and units: results.schema.json.')
