"""The numbers behind a campaign's figures and summary tables, from the rows of its results
table (pure: no ROS, no matplotlib; the plots are :mod:`hydro_ftc.campaign.figures`).

Rows are grouped by *condition* (every varied scenario key except ``fault.ct`` and
``sensor.seed``: e.g. the noise grade, the controller, the design setting) and, within a
condition, by *leak level* (the runs of one ``C_t``, over repetitions). Definitions (also in
docs/campaigns.md):

* P_D(level) = share of the level's runs whose first alarm is at or after T_f and at most
  ``detection_within_s`` after it; P_D,any the same without the time limit.
* P_FA(condition) = share of the condition's runs (faulty and fault-free) with a false alarm
  (I_m = 1 with no fault in force), with its one-sided 95 % upper bound (Clopper-Pearson).
* false alarms per hour = runs with a false alarm / exposure, the exposure being the time *at
  risk*: per run the fault-free time up to its first false alarm (the alarm latches, so a run
  can raise one), summed, in hours; with the one-sided 95 % upper bound of a Poisson rate
  (0 in T hours: < 2.996 / T).
* P_D by fault class: the same shares over the faulty runs of one true fault class (every
  class: a detection of a real fault is a detection whatever its class), with the runs whose
  isolation was right / wrong / undecided (``isolation_verdict``) and the median time from the
  onset to a right isolation (:func:`class_table`); the leak levels, P_D vs leak and the
  smallest detectable leak are over the internal-leak runs (:func:`leak_run`).
* leak size of a level = median of the ``figures.leak`` column over its runs (default the max
  fault leak flow, L/min; ``fault_leak_at_detection_lpm`` (a magnitude) uses the detected runs).
* smallest detectable leak of a condition with P_FA <= ``false_alarm_max``: the leak at which
  P_D reaches ``probability`` and stays there at every larger level, interpolated linearly in
  log(leak) between the two levels that bracket it (:func:`stats.crossing`), with a 95 %
  interval: the same crossing of the upper and of the lower Clopper-Pearson bound of each
  level's P_D (an upper end "above the grid" means n runs cannot show P_D >= probability at
  95 % confidence: 20 of 20 gives a lower bound of 0.83; 59 of 59 are needed for 0.95).
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Any, Collection, Sequence

import numpy as np

from . import stats

LEVEL_KEY = 'fault.ct'
NOT_CONDITIONS = {'fault.ct', 'sensor.seed'}


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f'{v:.3g}'
    return str(v)


def conditions(rows: list[dict], varied: Sequence[str], exclude: Collection[str] = ()
               ) -> OrderedDict:
    """OrderedDict {condition tuple: rows} in first-seen order, condition = ((key, value),..)."""
    keys = [k for k in varied if k not in NOT_CONDITIONS and k not in exclude
            and len({repr(r.get(k)) for r in rows}) > 1]
    out = OrderedDict()
    for r in rows:
        out.setdefault(tuple((k, r.get(k)) for k in keys), []).append(r)
    return out


def label(cond: tuple) -> str:
    return ', '.join(str(v) if k == 'label' else f'{k.split(".")[-1]}={_fmt(v)}'
                     for k, v in cond) or 'all runs'


def ct_of(r: dict) -> Any:
    return r.get('ct_true') if r.get('ct_true') is not None else r.get(LEVEL_KEY)


def detected_within(r: dict, within: float) -> bool:
    d = r.get('detection_delay_s')
    return bool(r.get('detected')) and d is not None and d <= within + 1e-12


def leak_run(r: dict) -> bool:
    """A faulty run of an internal leak (a table without ``true_fault_class``: any faulty
    run, as before the other classes existed)."""
    return bool(r.get('faulty')) and r.get('true_fault_class') in (None, 'internal_leak')


def level_table(rows: list[dict], fig: dict, leak_key: str | None = None) -> list[dict]:
    """Per-leak-level statistics of one condition's internal-leak runs, sorted by leak
    size."""
    leak_key = leak_key or fig['leak']
    within = fig['detection_within_s']
    levels = OrderedDict()
    for r in rows:
        if leak_run(r):
            levels.setdefault(ct_of(r), []).append(r)
    out = []
    for ct, rs in levels.items():
        leaks = [r.get(leak_key) for r in rs if r.get(leak_key) is not None]
        if not leaks:
            leaks = [r['max_fault_leak_flow_lpm'] for r in rs
                     if r.get('max_fault_leak_flow_lpm') is not None]
        delays = [r['detection_delay_s'] for r in rs if r.get('detected')]
        k = sum(detected_within(r, within) for r in rs)
        lo, hi = stats.binomial_interval(k, len(rs))  # type: ignore[misc]  # rs: never empty
        out.append({'ct': ct, 'runs': len(rs), 'leak_lpm': float(np.median(leaks)) if leaks
                    else None,
                    'detected_within': k,
                    'p_detect_within': k / len(rs),
                    'p_detect_within_lo': lo, 'p_detect_within_hi': hi,
                    'p_detect_any': sum(bool(r.get('detected')) for r in rs) / len(rs),
                    'p_false_alarm': sum(bool(r.get('false_alarm')) for r in rs) / len(rs),
                    'median_delay_s': float(np.median(delays)) if delays else None})
    out.sort(key=lambda e: (e['leak_lpm'] is None, e['leak_lpm'] or 0.0, e['ct']))
    return out


def _fault_free_s(r: dict) -> float:
    """The run's time without a fault in force (the core's, else T_f or the run length)."""
    if r.get('fault_free_time_s') is not None:
        return r['fault_free_time_s']
    if r.get('sim_seconds') is None:
        return 0.0
    return min(r['t_f_s'], r['sim_seconds']) if r.get('faulty') else r['sim_seconds']


def at_risk_s(r: dict) -> float:
    """Time at risk of a first false alarm: fault-free time up to the first false alarm."""
    free = _fault_free_s(r)
    first = r.get('first_false_alarm_s')
    if r.get('false_alarm') and first is not None:
        return min(free, first)
    return free


def false_alarm_stats(rows: list[dict]) -> dict[str, Any]:
    """False alarms of a condition's runs: dict with ``runs``, ``false_alarms`` (runs with
    one), ``P_FA`` and its 95 % upper bound ``P_FA_upper``, ``exposure_h`` (hours at risk),
    ``per_h`` and its 95 % upper bound ``per_h_upper`` (module docstring)."""
    n = len(rows)
    fa = sum(bool(r.get('false_alarm')) for r in rows)
    exp_h = sum(at_risk_s(r) for r in rows) / 3600.0
    return {'runs': n, 'false_alarms': fa, 'P_FA': fa / n if n else None,
            'P_FA_upper': stats.binomial_upper(fa, n), 'exposure_h': exp_h,
            'per_h': fa / exp_h if exp_h > 0 else None,
            'per_h_upper': stats.poisson_rate_upper(fa, exp_h)}


def fa_text(fa: dict) -> str:
    """'0 false alarms in 1.67 h (< 1.8 /h, 95 % upper bound)' of :func:`false_alarm_stats`."""
    if not fa['exposure_h']:
        return 'no fault-free time'
    up = fa['per_h_upper']
    rate = f'{fa["per_h"]:.3g} /h, ' if fa['false_alarms'] else ''
    return (f'{fa["false_alarms"]} false alarm(s) in {fa["runs"]} runs, {fa["exposure_h"]:.3g} h '
            f'at risk ({rate}< {up:.3g} /h at 95 %)')


def smallest_leak(levels: list[dict], probability: float) -> dict[str, Any] | None:
    """The smallest detectable leak of a condition's levels (sorted by leak): dict with
    ``leak_lpm`` (interpolated point, None if the largest level misses the probability),
    ``where`` (:func:`stats.crossing`), the 95 % interval ``leak_lo_lpm`` / ``leak_hi_lpm``
    (None: outside the grid), ``grid_leak_lpm`` / ``ct`` / ``median_delay_s`` of the first
    level at or above the probability."""
    lv = [e for e in levels if e['leak_lpm'] is not None and e['leak_lpm'] > 0]
    xs = [e['leak_lpm'] for e in lv]
    x, where = stats.crossing(xs, [e['p_detect_within'] for e in lv], probability)
    if x is None:
        return None
    lo, lo_where = stats.crossing(xs, [e['p_detect_within_hi'] for e in lv], probability)
    hi, hi_where = stats.crossing(xs, [e['p_detect_within_lo'] for e in lv], probability)
    first = next(e for e in lv if e['leak_lpm'] >= x - 1e-12)
    return {'leak_lpm': x, 'where': where,
            'leak_lo_lpm': None if lo_where == 'at_or_below_grid' else lo,
            'leak_hi_lpm': hi, 'grid_leak_lpm': first['leak_lpm'], 'ct': first['ct'],
            'median_delay_s': first['median_delay_s']}


def leak_text(best: dict | None) -> str:
    """'1.13 L/min (95 % CI 0.95 .. above the grid)' of :func:`smallest_leak`."""
    if best is None:
        return 'none (the largest leak tested misses the probability)'
    lo = 'below the grid' if best['leak_lo_lpm'] is None else f'{best["leak_lo_lpm"]:.3g}'
    hi = 'above the grid' if best['leak_hi_lpm'] is None else f'{best["leak_hi_lpm"]:.3g}'
    pre = '<= ' if best['where'] == 'at_or_below_grid' else ''
    return f'{pre}{best["leak_lpm"]:.3g} L/min (95 % interval {lo} .. {hi})'


def summary_rows(rows: list[dict], varied: Sequence[str], fig: dict) -> list[dict]:
    """One row per condition: runs, P_FA, false alarms/h, smallest detectable leak."""
    out = []
    for cond, rs in conditions(rows, varied).items():
        fa = false_alarm_stats(rs)
        levels = level_table(rs, fig)
        ok = fa['P_FA'] is not None and fa['P_FA'] <= fig['false_alarm_max'] + 1e-12
        best = smallest_leak(levels, fig['probability']) if ok else None
        out.append({'condition': label(cond), 'runs': len(rs),
                    'runs_per_level': min((e['runs'] for e in levels), default=0),
                    'P_FA': fa['P_FA'], 'P_FA_upper95': fa['P_FA_upper'],
                    'false_alarms': fa['false_alarms'], 'exposure_h': fa['exposure_h'],
                    'false_alarms_per_h': fa['per_h'], 'false_alarms_per_h_upper95':
                    fa['per_h_upper'], 'fa_ok': ok,
                    'smallest_leak_lpm': best['leak_lpm'] if best else None,
                    'smallest_leak_lo_lpm': best['leak_lo_lpm'] if best else None,
                    'smallest_leak_hi_lpm': best['leak_hi_lpm'] if best else None,
                    'smallest_leak_where': best['where'] if best else None,
                    'grid_level_leak_lpm': best['grid_leak_lpm'] if best else None,
                    'at_ct': best['ct'] if best else None,
                    'median_delay_s_there': best['median_delay_s'] if best else None})
    return out


def _mu_of(r: dict, base: dict) -> Any:
    """mu of a run: its own column when the table has one (a labelled point keeps it), else
    the base scenario's."""
    v = r.get('fault.mu')
    return v if v is not None else base.get('fault.mu')


def delay_panels(rows: list[dict], varied: Sequence[str], base: dict) -> list:
    """The heat map's data: [(condition, C_t values, mu values, median delay grid (NaN: not
    detected in >= 50 % of the cell's runs), detected fraction grid (-1: no runs))]."""
    conds = conditions([r for r in rows if leak_run(r)], varied, exclude={'fault.mu'})
    out = []
    for cond, rs in list(conds.items())[:6]:
        cts = sorted({ct_of(r) for r in rs})
        mus = sorted({_mu_of(r, base) for r in rs})
        grid = np.full((len(mus), len(cts)), np.nan)
        frac = np.zeros_like(grid)
        for i, mu in enumerate(mus):
            for j, ct in enumerate(cts):
                cell = [r for r in rs if ct_of(r) == ct and _mu_of(r, base) == mu]
                det = [r['detection_delay_s'] for r in cell if r.get('detected')]
                frac[i, j] = len(det) / len(cell) if cell else -1.0
                if cell and frac[i, j] >= 0.5:
                    grid[i, j] = float(np.median(det))
        out.append((cond, cts, mus, grid, frac))
    return out


def delay_scale(panels: list) -> tuple[float, float] | None:
    """(vmin, vmax) shared by every panel's colour bar; None when no cell was detected."""
    vals = np.concatenate([g[np.isfinite(g)] for _, _, _, g, _ in panels]) if panels else []
    if not len(vals):
        return None
    lo, hi = float(np.min(vals)), float(np.max(vals))
    return (lo, hi) if hi > lo else (lo - 0.05 * max(abs(lo), 1e-3), hi + 0.05 * max(abs(hi),
                                                                                  1e-3))


def leak_panels(rows: list[dict], varied: Sequence[str]) -> list:
    """The P-vs-leak panels: [(panel title, [(curve label, condition rows)])], one panel per
    value of the first condition key (the sensor grade, the point label) when the conditions
    have two or more keys, else one panel."""
    conds = conditions(rows, varied)
    keys = [k for k, _ in next(iter(conds))] if conds else []
    if len(keys) < 2:
        return [('', [(label(c), rs) for c, rs in conds.items()])] if conds else []
    panels = OrderedDict()
    for cond, rs in conds.items():
        head, rest = cond[:1], cond[1:]
        panels.setdefault(label(head), []).append((label(rest), rs))
    return list(panels.items())


def noise_key_of(rows: list[dict], fig: dict) -> str | None:
    """``figures.noise_key``, else the first ``sensor.noise_*`` column that varies."""
    if fig.get('noise_key'):
        return fig['noise_key']
    keys = [k for k in (rows[0] if rows else {}) if k.startswith('sensor.noise')]
    return next((k for k in keys if len({r.get(k) for r in rows}) > 1), None)




CLASS_ORDER = ('internal_leak', 'external_leak_a', 'external_leak_b', 'supply_drop', 'p1_bias',
               'p2_bias', 'friction', 'valve_gain', 'multiple')
"""The true fault classes in the order the tables and figures list them."""


def _verdict(r: dict) -> str | None:
    """The run's isolation verdict (a table without the column: from the classes)."""
    v = r.get('isolation_verdict')
    if v is not None or r.get('isolated_class') is None:
        return v
    iso = r['isolated_class']
    return ('undecided' if iso in ('none', 'unknown') else
            'right' if iso == r.get('true_fault_class') else 'wrong')


def class_table(rows: list[dict], fig: dict) -> list[dict]:
    """Per true fault class of the faulty runs (module docstring): runs, P_D within the window
    with its 95 % interval, P_D at all, the median delay, the runs with a false alarm, the
    isolation verdicts and the median onset -> right isolation time; in :data:`CLASS_ORDER`."""
    within = fig['detection_within_s']
    groups: dict[str, list[dict]] = {}
    for r in rows:
        if r.get('faulty'):
            groups.setdefault(r.get('true_fault_class') or 'internal_leak', []).append(r)
    out = []
    for cls in sorted(groups, key=lambda c: (CLASS_ORDER.index(c) if c in CLASS_ORDER
                                             else len(CLASS_ORDER), c)):
        rs = groups[cls]
        k = sum(detected_within(r, within) for r in rs)
        lo, hi = stats.binomial_interval(k, len(rs))  # type: ignore[misc]  # rs: never empty
        delays = [r['detection_delay_s'] for r in rs if r.get('detected')
                  and r.get('detection_delay_s') is not None]
        verdicts = [_verdict(r) for r in rs]
        to_iso = [r['isolation_time_s'] - r['t_f_s'] for r, v in zip(rs, verdicts)
                  if v == 'right' and r.get('isolation_time_s') is not None
                  and r.get('t_f_s') is not None]
        out.append({'fault_class': cls, 'runs': len(rs), 'detected_within': k,
                    'p_detect_within': k / len(rs), 'p_detect_within_lo': lo,
                    'p_detect_within_hi': hi,
                    'p_detect_any': sum(bool(r.get('detected')) for r in rs) / len(rs),
                    'median_delay_s': float(np.median(delays)) if delays else None,
                    'false_alarms': sum(bool(r.get('false_alarm')) for r in rs),
                    'isolated_right': verdicts.count('right'),
                    'isolated_wrong': verdicts.count('wrong'),
                    'undecided': verdicts.count('undecided'),
                    'median_onset_to_isolation_s': float(np.median(to_iso)) if to_iso
                    else None})
    return out
