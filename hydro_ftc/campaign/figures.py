"""The figures of a campaign's results table (matplotlib only, no ROS import): each plot draws
numbers of :mod:`hydro_ftc.campaign.statistics`, where their definitions are (also in
docs/campaigns.md)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..analysis.plots import DPI, plt
from ..core.metric_names import describe
from ..core.params import display_name
from .statistics import (class_table, conditions, ct_of, delay_panels, delay_scale,
                         detected_within, false_alarm_stats, label, leak_panels, leak_run,
                         level_table, noise_key_of, smallest_leak, summary_rows)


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
    cts = sorted({ct_of(r) for r in rows if leak_run(r)})
    for i, ct in enumerate(cts):
        pd = []
        for v in noises:
            rs = [r for r in rows if r.get(key) == v and leak_run(r) and ct_of(r) == ct]
            pd.append(sum(detected_within(r, fig['detection_within_s']) for r in rs) / len(rs)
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
    """FTC recovery time vs leak size (internal-leak runs with recovery_time_s); None without
    any."""
    rs = [r for r in rows if leak_run(r) and r.get('recovery_time_s') is not None
          and r.get('detected')]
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


def plot_by_class(rows: list[dict], fig: dict, path: str | Path) -> Path | None:
    """P_D within the window (95 % interval as an error bar), P_D at all and the share
    isolated right per true fault class (:func:`~hydro_ftc.campaign.statistics.class_table`);
    None with fewer than two classes among the faulty runs."""
    table = class_table(rows, fig)
    if len(table) < 2:
        return None
    x = np.arange(len(table))
    fig_, ax = plt.subplots(figsize=(max(7.0, 0.9 * len(table) + 3.2), 4.2))
    p = np.array([e['p_detect_within'] for e in table])
    err = np.array([[e['p_detect_within'] - e['p_detect_within_lo'] for e in table],
                    [e['p_detect_within_hi'] - e['p_detect_within'] for e in table]])
    w = 0.27
    ax.bar(x - w, p, w, yerr=err, capsize=2, color='tab:blue',
           label=f'P_D within {fig["detection_within_s"]:g} s (95 %)')
    ax.bar(x, [e['p_detect_any'] for e in table], w, color='tab:cyan', label='P_D at all')
    ax.bar(x + w, [e['isolated_right'] / e['runs'] for e in table], w, color='tab:green',
           label='isolated right')
    for i, e in enumerate(table):
        ax.text(i, 1.04, f'n={e["runs"]}', ha='center', fontsize=6)
    ax.set_xticks(x, [e['fault_class'] for e in table], rotation=30, ha='right', fontsize=7)
    ax.set_ylim(0.0, 1.12)
    ax.set_ylabel('share of the class\'s faulty runs')
    ax.set_title('detection and isolation by fault class', fontsize=9)
    ax.legend(fontsize=6, loc='upper left', bbox_to_anchor=(1.0, 1.0))  # beside the bars
    ax.grid(True, axis='y', alpha=0.3)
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
             'maximum for 1 s) against the leak size; censored runs are not drawn.'),
            ('by_class.png', lambda p: plot_by_class(rows, fig, p),
             'by class: fewer than two fault classes among the faulty runs',
             f'Per true fault class (plant truth): the share of its faulty runs detected '
             f'within {within} of the onset (error bar: 95 % Clopper-Pearson interval), '
             f'detected at all, and isolated as their class (the isolation at the end of the '
             f'fault episode); n = runs of the class.')]
    for name, fn, why, caption in jobs:
        p = fn(out_dir / name)
        if p is None:
            notes.append(why)
        else:
            paths.append((p, caption))
    return paths, notes, summary

