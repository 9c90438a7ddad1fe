"""Figures and summary tables of a campaign's results table (no ROS import).

Rows are grouped by *condition* (every varied scenario key except ``fault.ct`` and
``sensor.seed``: e.g. the noise grade, the controller, the design setting) and, within a
condition, by *leak level* (the runs of one ``C_t``, over repetitions). Definitions (also in
docs/campaigns.md):

* P_D(level) = share of the level's runs whose first alarm is at or after T_f and at most
  ``detection_within_s`` after it; P_D,any the same without the time limit.
* P_FA(condition) = share of the condition's runs (faulty and fault-free) with an alarm before
  T_f; false alarms per hour = those runs / the summed pre-fault time (a lower bound of the
  event rate: the alarm latches).
* leak size of a level = median of the ``figures.leak`` column over its runs (default the max
  fault leak flow, L/min; ``fault_leak_at_detection_lpm`` uses the detected runs).
* smallest detectable leak of a condition with P_FA <= ``false_alarm_max``: the smallest level
  leak L such that every level with a leak >= L has P_D >= ``probability``.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ..analysis.plots import DPI, plt

LEVEL_KEY = 'fault.ct'
NOT_CONDITIONS = {'fault.ct', 'sensor.seed'}


def _fmt(v):
    if isinstance(v, float):
        return f'{v:.3g}'
    return str(v)


def conditions(rows, varied, exclude=()):
    """OrderedDict {condition tuple: rows} in first-seen order, condition = ((key, value),..)."""
    keys = [k for k in varied if k not in NOT_CONDITIONS and k not in exclude
            and len({repr(r.get(k)) for r in rows}) > 1]
    out = OrderedDict()
    for r in rows:
        out.setdefault(tuple((k, r.get(k)) for k in keys), []).append(r)
    return out


def label(cond):
    return ', '.join(str(v) if k == 'label' else f'{k.split(".")[-1]}={_fmt(v)}'
                     for k, v in cond) or 'all runs'


def _ct(r):
    return r.get('ct_true') if r.get('ct_true') is not None else r.get(LEVEL_KEY)


def _within(r, within):
    d = r.get('detection_delay_s')
    return bool(r.get('detected')) and d is not None and d <= within + 1e-12


def level_table(rows, fig, leak_key=None):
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
        out.append({'ct': ct, 'runs': len(rs), 'leak_lpm': float(np.median(leaks)) if leaks
                    else None,
                    'p_detect_within': sum(_within(r, within) for r in rs) / len(rs),
                    'p_detect_any': sum(bool(r.get('detected')) for r in rs) / len(rs),
                    'p_false_alarm': sum(bool(r.get('false_alarm')) for r in rs) / len(rs),
                    'median_delay_s': float(np.median(delays)) if delays else None})
    out.sort(key=lambda e: (e['leak_lpm'] is None, e['leak_lpm'] or 0.0, e['ct']))
    return out


def false_alarm_stats(rows):
    """(P_FA, false alarms per hour, pre-fault hours) over the runs of a condition."""
    n = len(rows)
    fa = sum(bool(r.get('false_alarm')) for r in rows)
    pre_h = sum((min(r['t_f_s'], r['sim_seconds']) if r.get('faulty') else r['sim_seconds'])
                for r in rows if r.get('sim_seconds') is not None) / 3600.0
    return (fa / n if n else None), (fa / pre_h if pre_h > 0 else None), pre_h


def smallest_leak(levels, probability):
    """The smallest level leak with P_D >= probability at it and at every larger leak."""
    best = None
    for e in reversed([e for e in levels if e['leak_lpm'] is not None]):
        if e['p_detect_within'] + 1e-12 >= probability:
            best = e
        else:
            break
    return best


def summary_rows(rows, varied, fig):
    """One row per condition: runs, P_FA, false alarms/h, smallest detectable leak."""
    out = []
    for cond, rs in conditions(rows, varied).items():
        p_fa, fa_h, pre_h = false_alarm_stats(rs)
        levels = level_table(rs, fig)
        ok = p_fa is not None and p_fa <= fig['false_alarm_max'] + 1e-12
        best = smallest_leak(levels, fig['probability']) if ok else None
        out.append({'condition': label(cond), 'runs': len(rs),
                    'runs_per_level': min((e['runs'] for e in levels), default=0),
                    'P_FA': p_fa, 'false_alarms_per_h': fa_h, 'pre_fault_h': pre_h,
                    'fa_ok': ok,
                    'smallest_leak_lpm': best['leak_lpm'] if best else None,
                    'at_ct': best['ct'] if best else None,
                    'median_delay_s_there': best['median_delay_s'] if best else None})
    return out


def _save(fig_, path):
    fig_.tight_layout()
    fig_.savefig(path, dpi=DPI)
    plt.close(fig_)
    return Path(path)


def plot_delay_heatmap(rows, varied, base, path):
    """Median detection delay over C_t x mu (one panel per other condition); None if the
    table has no faulty runs."""
    mu_of = (lambda r: r.get('fault.mu')) if 'fault.mu' in varied else (
        lambda r: base.get('fault.mu'))
    conds = conditions([r for r in rows if r.get('faulty')], varied, exclude={'fault.mu'})
    conds = OrderedDict(list(conds.items())[:6])
    if not conds:
        return None
    n = len(conds)
    ncol = max(len({_ct(r) for r in rs}) for rs in conds.values())
    width = max(4.2, 0.45 * ncol + 2.0)
    per_row = min(n, 2)
    nrows = math.ceil(n / per_row)
    fig_, axes = plt.subplots(nrows, per_row, figsize=(width * per_row + 0.5, 3.6 * nrows),
                              squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, (cond, rs) in zip(axes.flat, conds.items()):
        cts = sorted({_ct(r) for r in rs})
        mus = sorted({mu_of(r) for r in rs})
        grid = np.full((len(mus), len(cts)), np.nan)
        frac = np.zeros_like(grid)
        for i, mu in enumerate(mus):
            for j, ct in enumerate(cts):
                cell = [r for r in rs if _ct(r) == ct and mu_of(r) == mu]
                det = [r['detection_delay_s'] for r in cell if r.get('detected')]
                frac[i, j] = len(det) / len(cell) if cell else -1.0
                if cell and frac[i, j] >= 0.5:
                    grid[i, j] = float(np.median(det))
        im = ax.imshow(grid, origin='lower', aspect='auto', cmap='viridis')
        ax.set_facecolor('0.85')
        for i in range(len(mus)):
            for j in range(len(cts)):
                txt = '' if frac[i, j] < 0 else (
                    'n/d' if np.isnan(grid[i, j]) else f'{grid[i, j]:.2f}')
                ax.text(j, i, txt, ha='center', va='center', fontsize=6,
                        color='k' if np.isnan(grid[i, j]) else 'w')
        ax.set_xticks(range(len(cts)), [f'{c:.2g}' for c in cts], rotation=60, fontsize=7)
        ax.set_yticks(range(len(mus)), [f'{m:.3g}' for m in mus], fontsize=7)
        ax.set_xlabel('C_t (m^3/(s sqrt Pa))')
        ax.set_ylabel('mu (1/s)')
        ax.set_title(label(cond), fontsize=8)
        fig_.colorbar(im, ax=ax, label='median detection delay (s)')
    fig_.suptitle('detection delay over C_t x mu (n/d: detected in < 50 % of runs)', fontsize=9)
    return _save(fig_, path)


def plot_p_vs_leak(rows, varied, fig, path):
    """P_D (within the window, and at all) and P_FA vs leak size, one line per condition."""
    conds = conditions(rows, varied)
    fig_, ax = plt.subplots(figsize=(7, 4.2))
    drawn = False
    for i, (cond, rs) in enumerate(conds.items()):
        lv = [e for e in level_table(rs, fig) if e['leak_lpm'] is not None and e['leak_lpm'] > 0]
        if not lv:
            continue
        drawn = True
        x = [e['leak_lpm'] for e in lv]
        c = f'C{i % 10}'
        ax.plot(x, [e['p_detect_within'] for e in lv], 'o-', color=c,
                label=f'P_D <= {fig["detection_within_s"]:g} s: {label(cond)}')
        ax.plot(x, [e['p_detect_any'] for e in lv], '.:', color=c, alpha=0.6)
        ax.plot(x, [e['p_false_alarm'] for e in lv], 'x--', color=c, alpha=0.8)
        best = smallest_leak(lv, fig['probability'])
        if best is not None:
            ax.axvline(best['leak_lpm'], color=c, lw=0.8, alpha=0.5)
    if not drawn:
        plt.close(fig_)
        return None
    ax.axhline(fig['probability'], color='k', lw=0.6, ls='--')
    ax.set_xscale('log')
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel(f'leak size ({fig["leak"]}, L/min)')
    ax.set_ylabel('probability')
    ax.set_title('P_D (o-: within window, .: at all), P_FA (x--) vs leak size', fontsize=9)
    ax.legend(fontsize=6, loc='best')
    ax.grid(True, which='both', alpha=0.3)
    return _save(fig_, path)


def noise_key_of(rows, fig):
    """``figures.noise_key``, else the first ``sensor.noise_*`` column that varies."""
    if fig.get('noise_key'):
        return fig['noise_key']
    keys = [k for k in (rows[0] if rows else {}) if k.startswith('sensor.noise')]
    return next((k for k in keys if len({r.get(k) for r in rows}) > 1), None)


def plot_p_vs_noise(rows, varied, fig, path):
    """P_FA and P_D per leak level vs the noise level (``figures.noise_key`` or the first
    varied ``sensor.noise_*`` key); None without a varied noise key."""
    key = noise_key_of(rows, fig)
    if key is None:
        return None
    noises = sorted({r.get(key) for r in rows if r.get(key) is not None})
    if len(noises) < 2:
        return None
    fig_, ax = plt.subplots(figsize=(7, 4.2))
    p_fa = [false_alarm_stats([r for r in rows if r.get(key) == v])[0] for v in noises]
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
    ax.set_xlabel(key)
    ax.set_ylabel('probability')
    ax.set_title(f'P_D (within {fig["detection_within_s"]:g} s) and P_FA vs noise', fontsize=9)
    ax.legend(fontsize=6)
    ax.grid(True, alpha=0.3)
    return _save(fig_, path)


def plot_smallest_leak(summary, fig, path):
    """Bar chart of the smallest detectable leak per condition (None if none found)."""
    ok = [s for s in summary if s['smallest_leak_lpm'] is not None]
    if not ok:
        return None
    fig_, ax = plt.subplots(figsize=(7, 0.5 * len(summary) + 1.5))
    y = np.arange(len(summary))
    vals = [s['smallest_leak_lpm'] if s['smallest_leak_lpm'] is not None else np.nan
            for s in summary]
    ax.barh(y, vals, color='tab:blue')
    for i, s in enumerate(summary):
        if s['smallest_leak_lpm'] is None:
            why = 'P_FA too high' if not s['fa_ok'] else 'none reaches P_D'
            ax.text(0, i, f' {why}', va='center', fontsize=7)
    ax.set_yticks(y, [s['condition'] for s in summary], fontsize=7)
    ax.set_xlabel('smallest leak (L/min)')
    ax.set_title(f'smallest leak with P_D >= {fig["probability"]:g} within '
                 f'{fig["detection_within_s"]:g} s at P_FA <= {fig["false_alarm_max"]:g}',
                 fontsize=9)
    return _save(fig_, path)


def plot_recovery(rows, varied, fig, path):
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
    ax.set_xlabel('leak size (L/min)')
    ax.set_ylabel('recovery time after detection (s)')
    ax.set_title('FTC recovery: |z1| back below its pre-fault max', fontsize=9)
    ax.legend(fontsize=6)
    ax.grid(True, which='both', alpha=0.3)
    return _save(fig_, path)


def make_figures(rows, varied, base, fig, out_dir):
    """Every figure that the table supports; returns (png paths, notes on the skipped)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths, notes = [], []
    summary = summary_rows(rows, varied, fig)
    jobs = [('delay_heatmap.png', lambda p: plot_delay_heatmap(rows, varied, base, p),
             'delay heat map: no faulty runs'),
            ('p_vs_leak.png', lambda p: plot_p_vs_leak(rows, varied, fig, p),
             'P vs leak: no faulty runs with a leak size'),
            ('p_vs_noise.png', lambda p: plot_p_vs_noise(rows, varied, fig, p),
             'P vs noise: no sensor.noise_* key varied (figures.noise_key)'),
            ('smallest_leak.png', lambda p: plot_smallest_leak(summary, fig, p),
             'smallest leak: no condition reaches the probability at an admissible P_FA'),
            ('recovery_time.png', lambda p: plot_recovery(rows, varied, fig, p),
             'recovery time: the core gives no recovery_time_s (or nothing was detected)')]
    for name, fn, why in jobs:
        p = fn(out_dir / name)
        if p is None:
            notes.append(why)
        else:
            paths.append(p)
    return paths, notes, summary


def _finite(x):
    return x is not None and not (isinstance(x, float) and math.isnan(x))
