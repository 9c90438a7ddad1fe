"""Figures and summary tables of a campaign's results table (no ROS import).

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

import math
from collections import OrderedDict
from pathlib import Path
from typing import Any, Collection, Sequence

import numpy as np

from ..analysis.plots import DPI, plt
from ..core.metric_names import describe
from ..core.params import display_name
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


def _ct(r: dict) -> Any:
    return r.get('ct_true') if r.get('ct_true') is not None else r.get(LEVEL_KEY)


def _within(r: dict, within: float) -> bool:
    d = r.get('detection_delay_s')
    return bool(r.get('detected')) and d is not None and d <= within + 1e-12


def level_table(rows: list[dict], fig: dict, leak_key: str | None = None) -> list[dict]:
    """Per-leak-level statistics of one condition's faulty runs, sorted by leak size."""
    leak_key = leak_key or fig['leak']
    within = fig['detection_within_s']
    levels = OrderedDict()
    for r in rows:
        if r.get('faulty'):
            levels.setdefault(_ct(r), []).append(r)
    out = []
    for ct, rs in levels.items():
        leaks = [r.get(leak_key) for r in rs if r.get(leak_key) is not None]
        if not leaks:
            leaks = [r['max_fault_leak_flow_lpm'] for r in rs
                     if r.get('max_fault_leak_flow_lpm') is not None]
        delays = [r['detection_delay_s'] for r in rs if r.get('detected')]
        k = sum(_within(r, within) for r in rs)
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


def _save(fig_: Any, path: str | Path) -> Path:
    fig_.tight_layout()
    fig_.savefig(path, dpi=DPI)
    plt.close(fig_)
    return Path(path)


def axis_label(key: str) -> str:
    """Readable axis label with the unit of a table column or scenario key."""
    decl = describe(key)
    if decl is not None:
        return decl.label
    return display_name(key)


def _mu_of(r: dict, base: dict) -> Any:
    """mu of a run: its own column when the table has one (a labelled point keeps it), else
    the base scenario's."""
    v = r.get('fault.mu')
    return v if v is not None else base.get('fault.mu')


def delay_panels(rows: list[dict], varied: Sequence[str], base: dict) -> list:
    """The heat map's data: [(condition, C_t values, mu values, median delay grid (NaN: not
    detected in >= 50 % of the cell's runs), detected fraction grid (-1: no runs))]."""
    conds = conditions([r for r in rows if r.get('faulty')], varied, exclude={'fault.mu'})
    out = []
    for cond, rs in list(conds.items())[:6]:
        cts = sorted({_ct(r) for r in rs})
        mus = sorted({_mu_of(r, base) for r in rs})
        grid = np.full((len(mus), len(cts)), np.nan)
        frac = np.zeros_like(grid)
        for i, mu in enumerate(mus):
            for j, ct in enumerate(cts):
                cell = [r for r in rs if _ct(r) == ct and _mu_of(r, base) == mu]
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


def plot_delay_heatmap(rows: list[dict], varied: Sequence[str], base: dict,
                       path: str | Path) -> Path | None:
    """Median detection delay over C_t x mu (one panel per other condition, one colour scale;
    no colour bar when nothing was detected); None if the table has no faulty runs or every
    panel would be a single cell (one C_t and one mu: the per-condition table says it)."""
    panels = delay_panels(rows, varied, base)
    if not panels or all(len(cts) * len(mus) <= 1 for _, cts, mus, _, _ in panels):
        return None
    scale = delay_scale(panels)
    n = len(panels)
    ncol = max(len(cts) for _, cts, _, _, _ in panels)
    width = max(4.2, 0.45 * ncol + 2.0)
    per_row = min(n, 2)
    nrows = math.ceil(n / per_row)
    fig_, axes = plt.subplots(nrows, per_row, figsize=(width * per_row + 0.5, 3.6 * nrows),
                              squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, (cond, cts, mus, grid, frac) in zip(axes.flat, panels):
        kw = {} if scale is None else {'vmin': scale[0], 'vmax': scale[1]}
        im = ax.imshow(grid, origin='lower', aspect='auto', cmap='viridis', **kw)
        ax.set_facecolor('0.85')
        for i in range(len(mus)):
            for j in range(len(cts)):
                txt = '' if frac[i, j] < 0 else (
                    'n/d' if np.isnan(grid[i, j]) else f'{grid[i, j]:.2f}')
                ax.text(j, i, txt, ha='center', va='center', fontsize=6,
                        color='k' if np.isnan(grid[i, j]) else 'w')
        ax.set_xticks(range(len(cts)), [f'{c:.3g}' for c in cts], rotation=60, fontsize=7)
        ax.set_yticks(range(len(mus)), [f'{m:.3g}' for m in mus], fontsize=7)
        ax.set_xlabel(display_name('fault.ct'), fontsize=8)
        ax.set_ylabel(display_name('fault.mu'), fontsize=8)
        ax.set_title(label(cond), fontsize=8)
        if np.isfinite(grid).any():   # a panel with nothing detected gets no colour bar
            fig_.colorbar(im, ax=ax, label='median detection delay (s)')
    title = 'median detection delay over C_t x mu\n(n/d: detected in < 50 % of the runs)'
    if scale is None:
        title += ' - no cell detected'
    fig_.suptitle(title, fontsize=9)
    return _save(fig_, path)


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


def plot_p_vs_leak(rows: list[dict], varied: Sequence[str], fig: dict,
                   path: str | Path) -> Path | None:
    """P_D within the window (with its 95 % interval), P_D at all and P_FA vs leak size, one
    panel per sensor grade / first condition key, one colour per remaining condition; the
    vertical line and band: the interpolated smallest detectable leak and its interval."""
    panels = leak_panels(rows, varied)
    drawn = []
    for title, curves in panels:
        lines = []
        for name, rs in curves:
            lv = [e for e in level_table(rs, fig) if e['leak_lpm'] is not None
                  and e['leak_lpm'] > 0]
            if lv:
                lines.append((name, lv, rs))
        if lines:
            drawn.append((title, lines))
    if not drawn or all(len(lv) < 2 for _, lines in drawn for _, lv, _ in lines):
        return None  # no curve: one leak level per condition (the tables give each P_D)
    n = len(drawn)
    fig_, axes = plt.subplots(1, n, figsize=(4.6 * n + 0.6, 4.4), squeeze=False, sharey=True)
    for ax, (title, lines) in zip(axes.flat, drawn):
        for i, (name, lv, _rs) in enumerate(lines):
            x = np.array([e['leak_lpm'] for e in lv])
            c = f'C{i % 10}'
            p = np.array([e['p_detect_within'] for e in lv])
            lo = np.array([e['p_detect_within_lo'] for e in lv])
            hi = np.array([e['p_detect_within_hi'] for e in lv])
            ax.fill_between(x, lo, hi, color=c, alpha=0.12, lw=0)
            ax.plot(x, p, 'o-', color=c, ms=3, label=f'{name or "P_D"}')
            ax.plot(x, [e['p_detect_any'] for e in lv], '.:', color=c, alpha=0.6)
            ax.plot(x, [e['p_false_alarm'] for e in lv], 'x--', color=c, alpha=0.8, ms=4)
            best = smallest_leak(lv, fig['probability'])
            if best is not None:
                ax.axvline(best['leak_lpm'], color=c, lw=0.8, alpha=0.6)
        ax.axhline(fig['probability'], color='k', lw=0.6, ls='--')
        ax.set_xscale('log')
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel(f'leak size: {axis_label(fig["leak"])}', fontsize=8)
        ax.set_title(title or 'all conditions', fontsize=9)
        ax.legend(fontsize=6, loc='lower right', title='o- P_D within '
                  f'{fig["detection_within_s"]:g} s (band: 95 %)\n.: P_D at all, x-- P_FA',
                  title_fontsize=6)
        ax.grid(True, which='both', alpha=0.3)
    axes.flat[0].set_ylabel('probability')
    for ax in axes.flat:  # every decade and its 2 and 5 labelled, as plain numbers
        readable_log_ticks(ax.xaxis)
    fig_.suptitle(f'detection probability vs leak size\n(dashed: P_D = {fig["probability"]:g}; '
                  'vertical line: the interpolated smallest detectable leak)', fontsize=9)
    return _save(fig_, path)


def readable_log_ticks(axis: Any) -> None:
    """Labelled ticks of a log axis as plain numbers (``%.3g``) at 1, 2 and 5 of every decade,
    or about six round values when the axis spans less than a decade and a half: a narrow
    range (0.85-1.5 L/min) gets several labels instead of matplotlib's one or two."""
    from matplotlib.ticker import (FixedLocator, FuncFormatter, LogLocator, MaxNLocator,
                                   NullFormatter)
    lo, hi = sorted(axis.get_view_interval())
    decades = np.log10(hi / lo) if lo > 0 and hi > 0 else 3.0
    if decades >= 1.5:
        axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    else:  # a narrow range: about six round values, evenly spaced in the linear sense
        ticks = [v for v in MaxNLocator(nbins=6).tick_values(lo, hi) if lo <= v <= hi]
        axis.set_major_locator(FixedLocator(ticks))
    axis.set_major_formatter(FuncFormatter(lambda v, _pos: f'{v:.3g}'))
    axis.set_minor_locator(LogLocator(base=10, subs=tuple(range(2, 10))))
    axis.set_minor_formatter(NullFormatter())


def noise_key_of(rows: list[dict], fig: dict) -> str | None:
    """``figures.noise_key``, else the first ``sensor.noise_*`` column that varies."""
    if fig.get('noise_key'):
        return fig['noise_key']
    keys = [k for k in (rows[0] if rows else {}) if k.startswith('sensor.noise')]
    return next((k for k in keys if len({r.get(k) for r in rows}) > 1), None)


def plot_p_vs_noise(rows: list[dict], varied: Sequence[str], fig: dict,
                    path: str | Path) -> Path | None:
    """P_FA and P_D per leak level vs the noise level (``figures.noise_key`` or the first
    varied ``sensor.noise_*`` key); None without a varied noise key."""
    key = noise_key_of(rows, fig)
    if key is None:
        return None
    noises = sorted({r[key] for r in rows if r.get(key) is not None})
    if len(noises) < 2:
        return None
    fig_, ax = plt.subplots(figsize=(7, 4.2))
    p_fa = [false_alarm_stats([r for r in rows if r.get(key) == v])['P_FA'] for v in noises]
    ax.plot(noises, p_fa, 'kx--', label='P_FA (all runs)')
    cts = sorted({_ct(r) for r in rows if r.get('faulty')})
    for i, ct in enumerate(cts):
        pd = []
        for v in noises:
            rs = [r for r in rows if r.get(key) == v and r.get('faulty') and _ct(r) == ct]
            pd.append(sum(_within(r, fig['detection_within_s']) for r in rs) / len(rs)
                      if rs else np.nan)
        ax.plot(noises, pd, 'o-', color=f'C{i % 10}', label=f'P_D, C_t={ct:.2g}')
    ax.axhline(fig['probability'], color='k', lw=0.6, ls='--')
    if min(noises) > 0:
        ax.set_xscale('log')
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel(axis_label(key))
    ax.set_ylabel('probability')
    ax.set_title(f'P_D (within {fig["detection_within_s"]:g} s) per C_t and P_FA vs '
                 f'{display_name(key, unit=False)}', fontsize=9)
    ax.legend(fontsize=6)
    ax.grid(True, alpha=0.3)
    return _save(fig_, path)


def plot_smallest_leak(summary: list[dict], fig: dict, path: str | Path) -> Path | None:
    """Bar chart of the smallest detectable leak per condition (None if none found)."""
    ok = [s for s in summary if s['smallest_leak_lpm'] is not None]
    if not ok:
        return None
    fig_, ax = plt.subplots(figsize=(7, 0.5 * len(summary) + 1.5))
    y = np.arange(len(summary))
    vals = [s['smallest_leak_lpm'] if s['smallest_leak_lpm'] is not None else np.nan
            for s in summary]
    ax.barh(y, vals, color='tab:blue', alpha=0.6)
    for i, s in enumerate(summary):
        if s['smallest_leak_lpm'] is None:
            why = 'P_FA too high' if not s['fa_ok'] else 'none reaches P_D'
            ax.text(0, i, f' {why}', va='center', fontsize=7)
            continue
        x = s['smallest_leak_lpm']
        lo, hi = s['smallest_leak_lo_lpm'], s['smallest_leak_hi_lpm']
        # a closed line only between ends that lie in the grid; an open end is an arrow
        ax.plot([x if lo is None else lo, x if hi is None else hi], [i, i], 'k-', lw=1)
        for end, tip in ((lo, x / 1.6), (hi, x * 1.6)):
            if end is None:  # below / above the grid (the verdict's words)
                ax.annotate('', xy=(tip, i), xytext=(x, i),
                            arrowprops={'arrowstyle': '->', 'lw': 1})
    ax.set_yticks(y, [s['condition'] for s in summary], fontsize=7)
    ax.set_xlabel('smallest detectable leak (L/min), interpolated\nline: 95 % interval '
                  '(arrow: an end below or above the grid)', fontsize=8)
    ax.set_title(f'smallest leak with P_D >= {fig["probability"]:g} within '
                 f'{fig["detection_within_s"]:g} s at P_FA <= {fig["false_alarm_max"]:g}',
                 fontsize=9)
    return _save(fig_, path)


def plot_recovery(rows: list[dict], varied: Sequence[str], fig: dict,
                  path: str | Path) -> Path | None:
    """FTC recovery time vs leak size (runs with recovery_time_s); None without any."""
    rs = [r for r in rows if r.get('recovery_time_s') is not None and r.get('detected')]
    if not rs:
        return None
    fig_, ax = plt.subplots(figsize=(7, 4.2))
    for i, (cond, group) in enumerate(conditions(rs, varied).items()):
        x = [r.get(fig['leak']) or r.get('max_fault_leak_flow_lpm') for r in group]
        ax.plot(x, [r['recovery_time_s'] for r in group], 'o', color=f'C{i % 10}', ms=3,
                label=label(cond))
    ax.set_xscale('log')
    ax.set_xlabel(f'leak size: {axis_label(fig["leak"])}')
    ax.set_ylabel('recovery time after detection (s)')
    ax.set_title('FTC recovery: |z1| back below its pre-fault max', fontsize=9)
    ax.legend(fontsize=6)
    ax.grid(True, which='both', alpha=0.3)
    return _save(fig_, path)


def make_figures(rows: list[dict], varied: Sequence[str], base: dict, fig: dict,
                 out_dir: str | Path) -> tuple[list[tuple[Path, str]], list[str], list[dict]]:
    """Every figure that the table supports; returns ([(png path, caption)], notes on the
    skipped, summary rows)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths, notes = [], []
    summary = summary_rows(rows, varied, fig)
    within = f'{fig["detection_within_s"]:g} s'
    leak = axis_label(fig['leak'])
    jobs = [('delay_heatmap.png', lambda p: plot_delay_heatmap(rows, varied, base, p),
             'delay heat map: no faulty runs, or one C_t x mu cell per condition (its delay '
             'is in the per-condition table)',
             'Median detection delay in s of each C_t x mu cell (the runs of one leak level '
             'and fault rate), one panel per condition, one colour scale; n/d: detected in '
             'fewer than half of the cell\'s runs.'),
            ('p_vs_leak.png', lambda p: plot_p_vs_leak(rows, varied, fig, p),
             'P vs leak: no faulty runs with a leak size, or one leak level per condition '
             '(no curve to draw; the per-condition table gives each P_D)',
             f'Detection probability P_D within {within} of the onset (o-, shaded: its 95 % '
             f'Clopper-Pearson interval), P_D at all (dotted) and the false-alarm share P_FA '
             f'(x--) against the leak size ({leak}, median per C_t level), one panel per '
             f'sensor grade (first condition key); the vertical line is the interpolated '
             f'smallest detectable leak.'),
            ('p_vs_noise.png', lambda p: plot_p_vs_noise(rows, varied, fig, p),
             'P vs noise: no sensor.noise_* key varied (figures.noise_key)',
             f'P_FA over all runs and P_D within {within} per C_t against the noise level.'),
            ('smallest_leak.png', lambda p: plot_smallest_leak(summary, fig, p),
             'smallest leak: no condition reaches the probability at an admissible P_FA',
             f'Smallest detectable leak per condition (P_D >= {fig["probability"]:g} within '
             f'{within} there and at every larger leak, interpolated), with its 95 % '
             f'interval; conditions with P_FA > {fig["false_alarm_max"]:g} get none.'),
            ('recovery_time.png', lambda p: plot_recovery(rows, varied, fig, p),
             'recovery time: no detected run recovered (|z1| below its pre-fault maximum for '
             'the 1 s hold window) before its end',
             'FTC recovery time after the detection (|z1| back at or below its pre-fault '
             'maximum for 1 s) against the leak size; censored runs are not drawn.')]
    for name, fn, why, caption in jobs:
        p = fn(out_dir / name)
        if p is None:
            notes.append(why)
        else:
            paths.append((p, caption))
    return paths, notes, summary

