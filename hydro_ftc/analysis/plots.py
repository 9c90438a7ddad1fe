"""Figures of a run, equivalent to the paper's Figures 3-14, and the run report (no ROS import).

Every function takes *traces* (dicts of numpy arrays with the names of
:data:`hydro_ftc.core.metrics.TRACE_FIELDS`), so the offline simulator (``hydro-ftc simulate``) and
the bag analysis (``hydro-ftc analyze``) draw the same figures from the same data.

* :func:`plot_detection` - V3 (39) and Vr (42) on a log axis, V3 chopped off above the
  threshold's range like the paper's figures, with I_m (45) on a second axis, the fault time
  T_f and the first detection marked.
* :func:`plot_tracking` - tracking error z1 in mm (NRC vs FTC) and y vs y_ref.
* :func:`plot_theta` - theta_hat vs the true C_t and the true C_t eta(t) ramp (12).
* :func:`plot_input` - the valve command u with the +-10 V limits.
* :func:`plot_leakage` - total and fault leak flow (11) in L/min and the FTC's estimate.
* :func:`plot_run` - all of the above for a set of labelled traces; :func:`write_report`
  writes report.md and a self-contained report.html (PNGs embedded) with the metrics table.

matplotlib runs on the Agg backend (no display needed) and is imported on first use, so that
``analyze --no-plots`` never loads it. A long run is drawn from a :class:`Decimator` envelope
(min and max of every field per time bucket, ~2 points per pixel), never from 3.6 M samples.
The fault's onset is the recorded truth's (:func:`fault_onset`) unless given.
"""
from __future__ import annotations

import base64
import html
import math
import re
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np


class _LazyPyplot:
    """``matplotlib.pyplot`` on the Agg backend, imported when first used."""

    def __getattr__(self, name: str) -> Any:
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as pyplot
        return getattr(pyplot, name)


plt = _LazyPyplot()

DPI = 150
U_LIMIT_V = 10.0
"""Default input limit drawn by :func:`plot_input` (Table 1: |u| <= 10 V)."""
V3_CHOP_FACTOR = 1e3
"""V3 is drawn up to this factor above the largest Vr ("V3 is chopped off" in the paper)."""

_COLORS = {'nrc': 'tab:red', 'ftc': 'tab:blue'}


def _arr(trace: Mapping[str, Any], name: str) -> np.ndarray:
    return np.asarray(trace[name], dtype=float)


def _color(label: str, i: int) -> str:
    low = str(label).lower()
    for key, col in _COLORS.items():
        if key in low:
            return col
    return f'C{i % 10}'


def slug(label: str) -> str:
    """A file-name-safe version of a label ("FTC (case 1)" -> "ftc_case_1")."""
    s = re.sub(r'[^A-Za-z0-9]+', '_', str(label)).strip('_').lower()
    return s or 'run'


def fault_onset(trace: Mapping[str, Any]) -> float | None:
    """T_f (s) as the plant recorded it: ``t_f_s`` at the first sample with a fault class set
    (:func:`hydro_ftc.core.metrics.fault_set`; None without a fault or without the truth
    fields)."""
    if 't_f_s' not in trace or 't_s' not in trace:
        return None
    from ..core.metrics import fault_set
    idx = np.flatnonzero(fault_set(trace))
    return float(_arr(trace, 't_f_s')[idx[0]]) if len(idx) else None


def fault_spans(trace: Mapping[str, Any]) -> list[tuple[float, float, bool]]:
    """``[(start s, end s, ended)]`` of the intervals in which a fault of any class was in
    force, as :mod:`hydro_ftc.core.metrics` defines it (:func:`~hydro_ftc.core.metrics.
    fault_in_force`); ``ended`` is False for an interval still in force at the end of the
    trace (censored)."""
    if 't_s' not in trace:
        return []
    from ..core.metrics import fault_in_force
    return on_spans(_arr(trace, 't_s'), fault_in_force(trace))


def on_spans(t: np.ndarray, on: np.ndarray) -> list[tuple[float, float, bool]]:
    """``[(first t, first t after, ended)]`` of the runs of True in ``on`` (``ended`` False for
    a run reaching the last sample; its end is then the last t)."""
    if not len(t) or not on.any():
        return []
    edges = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(float(t[a]), float(t[b]) if b < len(t) else float(t[-1]), bool(b < len(t)))
            for a, b in zip(starts, stops)]


class Decimator:
    """Min/max envelope of a trace fed in chunks: per time bucket of ``duration_s / points``
    (at least one period), two rows - the minimum then the maximum of every field (times: the
    bucket's first and last sample) - so a line plot of the result has the full trace's
    envelope. Memory:
    ~2 ``points`` rows whatever the run's length. Runs of at most 2 ``points`` samples are
    kept as they are.
    """

    def __init__(self, duration_s: float, points: int = 2000, period_s: float = 1e-3) -> None:
        self.width = max(float(duration_s) / max(int(points), 1), float(period_s))
        self.raw_limit = 2 * int(points)
        self.raw: list | None = []  # chunks while the run is short
        self.raw_rows = 0
        self.out = []          # decimated chunks (dicts)
        self.carry: dict[str, np.ndarray] | None = None  # rows of the last, open bucket

    def add(self, chunk: Mapping[str, np.ndarray]) -> None:
        chunk = {k: np.asarray(v, dtype=float) for k, v in chunk.items()}
        if self.raw is not None:
            self.raw.append(chunk)
            self.raw_rows += len(chunk['t_s'])
            if self.raw_rows <= self.raw_limit:
                return
            pending, self.raw = self.raw, None
            for c in pending:
                self._bucket(c)
            return
        self._bucket(chunk)

    def _bucket(self, chunk: dict[str, np.ndarray]) -> None:
        if self.carry is not None:
            keys = [k for k in chunk if k in self.carry]
            chunk = {k: np.concatenate([self.carry[k], chunk[k]]) for k in keys}
        t = chunk['t_s']
        if not len(t):
            return
        b = np.floor(np.nan_to_num(t, nan=0.0) / self.width).astype(np.int64)
        last = b[-1]
        close = b < last
        self.carry = {k: v[~close] for k, v in chunk.items()}
        if close.any():
            self.out.append(_envelope({k: v[close] for k, v in chunk.items()}, b[close]))

    def result(self) -> dict[str, np.ndarray]:
        """The envelope trace (dict of arrays; the raw trace of a short run)."""
        if self.raw is not None:
            if not self.raw:
                return {}
            keys = [k for k in self.raw[0] if all(k in c for c in self.raw)]
            return {k: np.concatenate([c[k] for c in self.raw]) for k in keys}
        parts = list(self.out)
        if self.carry is not None and len(self.carry['t_s']):
            t = self.carry['t_s']
            parts.append(_envelope(self.carry, np.zeros(len(t), np.int64)))
        if not parts:
            return {}
        keys = [k for k in parts[0] if all(k in p for p in parts)]
        return {k: np.concatenate([p[k] for p in parts]) for k in keys}


def _envelope(chunk: dict[str, np.ndarray], b: np.ndarray) -> dict[str, np.ndarray]:
    """Two rows per bucket id in ``b`` (sorted): min then max (or max then min)."""
    starts = np.flatnonzero(np.concatenate([[True], b[1:] != b[:-1]]))
    ends = np.concatenate([starts[1:], [len(b)]])
    n = len(starts)
    out = {}
    t = chunk['t_s']
    out['t_s'] = np.empty(2 * n)
    out['t_s'][0::2] = t[starts]
    out['t_s'][1::2] = t[ends - 1]
    for k, v in chunk.items():
        if k == 't_s':
            continue
        w = np.where(np.isfinite(v), v, np.nan)
        filled_lo = np.where(np.isnan(w), np.inf, w)
        filled_hi = np.where(np.isnan(w), -np.inf, w)
        lo = np.minimum.reduceat(filled_lo, starts)
        hi = np.maximum.reduceat(filled_hi, starts)
        lo = np.where(np.isinf(lo) & (lo > 0), np.nan, lo)
        hi = np.where(np.isinf(hi) & (hi < 0), np.nan, hi)
        col = np.empty(2 * n)
        col[0::2], col[1::2] = lo, hi
        out[k] = col
    return out


def first_detection(trace: Mapping[str, Any]) -> float | None:
    """Time of the first sample with I_m = 1, or None."""
    i_m = _arr(trace, 'i_m') > 0.5
    return float(_arr(trace, 't_s')[np.argmax(i_m)]) if i_m.any() else None


def _mark_times(ax: Any, t_f: float | None, t_det: float | None, with_labels: bool = True
               ) -> None:
    if t_f is not None:
        ax.axvline(t_f, color='dimgray', ls='-.', lw=1.0,
                   label=f'fault T_f = {t_f:.3f} s' if with_labels else None)
    if t_det is not None:
        ax.axvline(t_det, color='tab:orange', ls=':', lw=1.5,
                   label=f'first detection {t_det:.3f} s' if with_labels else None)


def _finish(fig: Any, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_detection(trace: Mapping[str, Any], path: Path, title: str = '',
                   t_f_s: float | None = None, t_det_s: float | None = None) -> Path:
    """V3 and Vr (log axis, V3 chopped off) as in Figs 4, 8, 12; the alarm I_m = 1 (45) as red
    spans in a band along the top (a flag, not a third curve), the time a fault was in force
    (recorded truth) shaded grey, each episode's end marked."""
    t, v3, vr, i_m = _arr(trace, 't_s'), _arr(trace, 'v3'), _arr(trace, 'vr'), _arr(trace, 'i_m')
    t_f = t_f_s if t_f_s is not None else fault_onset(trace)
    t_det = first_detection(trace) if t_det_s is None else t_det_s
    pos_vr = vr[vr > 0.0]
    pos_v3 = v3[v3 > 0.0]
    top = (pos_vr.max() if len(pos_vr) else (pos_v3.max() if len(pos_v3) else 1.0))
    top *= V3_CHOP_FACTOR
    ref = np.concatenate([pos_vr, pos_v3]) if len(pos_vr) + len(pos_v3) else np.array([1.0])
    floor = max(float(np.percentile(ref, 1.0)), top * 1e-12)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.semilogy(t, np.clip(v3, floor, top), color='tab:blue', lw=0.8, label='V3 (39)')
    ax.semilogy(t, np.clip(vr, floor, top), color='tab:green', lw=1.5, label='Vr (42)')
    if np.any(v3 > top):
        ax.text(0.99, 0.90, f'V3 chopped off above {top:.3g}', transform=ax.transAxes,
                va='top', ha='right', fontsize=8, color='tab:blue')
    _mark_times(ax, t_f, t_det)
    if t_det is not None:
        k = int(np.argmax(i_m > 0.5))
        ax.plot([t_det], [min(max(v3[k], floor), top)], 'o', color='tab:orange', ms=6)
    band = ax.get_xaxis_transform()  # x in data, y in axes fractions
    for n, (a, b, _ended) in enumerate(fault_spans(trace)):
        ax.axvspan(a, b, color='0.5', alpha=0.12, lw=0,
                   label='fault in force (plant truth)' if n == 0 else None)
        if _ended:
            ax.axvline(b, color='dimgray', ls='--', lw=1.0,
                       label='fault removed' if n == 0 else None)
    alarm = np.isfinite(i_m) & (i_m > 0.5)
    for n, (a, b, _ended) in enumerate(on_spans(t, alarm)):
        ax.fill_between([a, b], 0.93, 1.0, transform=band, color='tab:red', alpha=0.75, lw=0,
                        label='I_m = 1: alarm (45)' if n == 0 else None)
    ax.set_xlabel('time t (s)')
    ax.set_ylabel('V3 (39), Vr (42) (-, log scale)')
    ax.set_ylim(floor, top * 8.0)  # room for the alarm band above the curves
    ax.legend(loc='upper left', bbox_to_anchor=(0.0, 0.92), fontsize=7)
    ax.set_title(f'{title}: fault detection V3 vs Vr' if title else 'Fault detection V3 vs Vr')
    ax.grid(True, which='major', alpha=0.3)
    return _finish(fig, path)


def plot_tracking(traces: Mapping[str, Mapping[str, Any]], path: Path, title: str = '',
                  t_f_s: float | None = None) -> Path:
    """Tracking error z1 in mm for each trace (NRC vs FTC) and y vs y_ref (Figs 3, 7, 11)."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    t_f = t_f_s
    for i, (label, tr) in enumerate(traces.items()):
        t = _arr(tr, 't_s')
        col = _color(label, i)
        ax1.plot(t, 1e3 * _arr(tr, 'z1_m'), color=col, lw=0.8, label=f'{label}')
        ax2.plot(t, 1e3 * _arr(tr, 'y_m'), color=col, lw=0.8, label=f'y ({label})')
        if t_f is None:
            t_f = fault_onset(tr)
    first = next(iter(traces.values()))
    ax2.plot(_arr(first, 't_s'), 1e3 * _arr(first, 'y_ref_m'), 'k--', lw=0.8,
             label='y_ref = x_1d')
    for ax in (ax1, ax2):
        _mark_times(ax, t_f, None)
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper right', fontsize=8)
    ax1.set_ylabel('tracking error z1 (mm)')
    ax2.set_ylabel('position y (mm)')
    ax2.set_xlabel('time t (s)')
    ax1.set_title(f'{title}: tracking' if title else 'Tracking')
    return _finish(fig, path)


def plot_theta(trace: Mapping[str, Any], ct_true: float | None, path: Path, title: str = '',
               t_f_s: float | None = None, t_det_s: float | None = None) -> Path:
    """theta_hat vs the true C_t and the true C_t eta(t) (Figs 5, 9, 13)."""
    t = _arr(trace, 't_s')
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(t, _arr(trace, 'theta_hat'), color='tab:blue', lw=1.2, label='theta_hat (47)')
    if ct_true is not None:
        ax.axhline(float(ct_true), color='k', ls='--', lw=1.0, label=f'true C_t = {ct_true:.3g}')
    if 'ct_true' in trace and 'eta' in trace:
        ax.plot(t, _arr(trace, 'ct_true') * _arr(trace, 'eta'), color='tab:green', lw=1.0,
                label='C_t eta(t - T_f) (12)')
    t_f = t_f_s if t_f_s is not None else fault_onset(trace)
    _mark_times(ax, t_f, first_detection(trace) if t_det_s is None else t_det_s)
    ax.set_xlabel('time t (s)')
    ax.set_ylabel('leakage coefficient (m^3/(s sqrt(Pa)))')
    ax.set_title(f'{title}: estimate of C_t' if title else 'Estimate of C_t')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize=8)
    return _finish(fig, path)


def plot_pressures(trace: Mapping[str, Any], path: Path, title: str = '',
                   t_f_s: float | None = None) -> Path:
    """Chamber pressures P1, P2 (MPa) of one trace: measured, and the plant's truth when
    recorded (a sensor bias or noise shows as their difference)."""
    t = _arr(trace, 't_s')
    fig, ax = plt.subplots(figsize=(8, 4.2))
    for name, truth, col in (('p1_pa', 'p1_true_pa', 'tab:blue'),
                             ('p2_pa', 'p2_true_pa', 'tab:orange')):
        label = name[:2].upper()
        ax.plot(t, 1e-6 * _arr(trace, name), color=col, lw=0.7, label=f'{label} (measured)')
        if truth in trace and np.isfinite(_arr(trace, truth)).any():
            ax.plot(t, 1e-6 * _arr(trace, truth), color=col, lw=0.7, ls=':', alpha=0.8,
                    label=f'{label} (plant truth)')
    t_f = t_f_s if t_f_s is not None else fault_onset(trace)
    _mark_times(ax, t_f, None)
    ax.set_xlabel('time t (s)')
    ax.set_ylabel('chamber pressure (MPa)')
    ax.grid(True, alpha=0.3)
    # below the axes: never over the curves
    ax.legend(loc='upper center', bbox_to_anchor=(0.5, -0.17), fontsize=7, ncol=5,
              frameon=False)
    ax.set_title(f'{title}: chamber pressures' if title else 'Chamber pressures')
    return _finish(fig, path)


def plot_input(traces: Mapping[str, Mapping[str, Any]], path: Path, title: str = '',
               u_limit_v: float = U_LIMIT_V) -> Path:
    """Valve command u (V) of each trace with the +-u_max limits (Figs 6, 10, 14)."""
    n = len(traces)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.6 * n + 0.8), sharex=True, squeeze=False)
    for i, (label, tr) in enumerate(traces.items()):
        ax = axes[i, 0]
        ax.plot(_arr(tr, 't_s'), _arr(tr, 'u_v'), color=_color(label, i), lw=0.6,
                label=f'u ({label})')
        for s in (1, -1):
            ax.axhline(s * u_limit_v, color='k', ls='--', lw=0.8,
                       label=f'+-{u_limit_v:g} V limit' if s > 0 else None)
        ax.set_ylim(-1.2 * u_limit_v, 1.2 * u_limit_v)
        ax.set_ylabel('input u (V)')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper right', fontsize=8)
    axes[-1, 0].set_xlabel('time t (s)')
    axes[0, 0].set_title(f'{title}: control input' if title else 'Control input')
    return _finish(fig, path)


def leakage_figure(trace: Mapping[str, Any], title: str = '', t_f_s: float | None = None,
                   t_det_s: float | None = None) -> Any:
    """The leakage figure (matplotlib Figure, not saved): the legend sits below the axes, so
    it never covers the data."""
    t = _arr(trace, 't_s')
    fig, ax = plt.subplots(figsize=(8, 5.4))
    ax.plot(t, _arr(trace, 'q_leak_lpm'), color='tab:gray', lw=0.8,
            label='total internal leakage C_l P_L + fault (11)')
    ax.plot(t, _arr(trace, 'fault_leak_lpm'), color='tab:red', lw=0.8,
            label='fault leakage eta C_t sqrt|P_L| sgn P_L')
    ax.plot(t, np.abs(_arr(trace, 'fault_leak_lpm')), color='tab:red', lw=0.6, alpha=0.35,
            label='|fault leakage| (compare with the estimate)')
    ax.plot(t, _arr(trace, 'leak_lpm_est'), color='tab:blue', lw=0.8, ls='--',
            label='estimate theta_hat sqrt|P_L| (magnitude)')
    t_f = t_f_s if t_f_s is not None else fault_onset(trace)
    _mark_times(ax, t_f, first_detection(trace) if t_det_s is None else t_det_s)
    ax.set_xlabel('time t (s)')
    ax.set_ylabel('leak flow (L/min)')
    ax.set_title(f'{title}: internal leakage' if title else 'Internal leakage')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper center', bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=8,
              frameon=False)
    return fig


def plot_leakage(trace: Mapping[str, Any], path: Path, title: str = '',
                 t_f_s: float | None = None, t_det_s: float | None = None) -> Path:
    """Total leak flow, fault leak flow (11) and the FTC's estimate, in L/min."""
    return _finish(leakage_figure(trace, title, t_f_s, t_det_s), path)


def _ct_of(trace: Mapping[str, Any]) -> float | None:
    if 'ct_true' in trace and len(trace['ct_true']):
        return float(np.max(_arr(trace, 'ct_true')))
    return None


def plot_run(traces: Mapping[str, Any], out_dir: str | Path, title: str,
             t_f_s: float | None = None, detections: Mapping[str, float | None] | None = None
             ) -> list[Path]:
    """Write every figure of a run (one or several labelled traces) into ``out_dir``.

    ``traces`` is ``{label: trace}`` (e.g. ``{'NRC': tr_nrc, 'FTC': tr_ftc}``). Per-trace
    figures are named ``detection_<label>.png`` etc.; the overlays ``tracking.png`` and
    ``input.png``. ``detections`` = ``{label: first detection s}`` from the metrics (a
    decimated trace stamps a bucket's maximum at the bucket's last sample, so the first
    detection read off it can be late by a bucket); without it, the trace's own. Returns the
    list of written paths (PNG, 150 dpi).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    traces = dict(traces)
    paths = [plot_tracking(traces, out_dir / 'tracking.png', title, t_f_s),
             plot_input(traces, out_dir / 'input.png', title)]
    for label, tr in traces.items():
        s = slug(label)
        sub = f'{title} [{label}]' if title else str(label)
        t_det = (detections or {}).get(label)
        paths.append(plot_detection(tr, out_dir / f'detection_{s}.png', sub, t_f_s, t_det))
        paths.append(plot_theta(tr, _ct_of(tr), out_dir / f'theta_{s}.png', sub, t_f_s, t_det))
        paths.append(plot_leakage(tr, out_dir / f'leakage_{s}.png', sub, t_f_s, t_det))
        if 'p1_pa' in tr and 'p2_pa' in tr:
            paths.append(plot_pressures(tr, out_dir / f'pressures_{s}.png', sub, t_f_s))
    return paths


# --- report -------------------------------------------------------------------------------

FIGURE_CAPTIONS = (
    ('tracking', 'Tracking. Top: the tracking error z1 = y - y_ref in mm of {runs}; bottom: the '
                 'position y against the reference y_ref = x_1d. The dash-dot line is the fault '
                 'onset T_f.'),
    ('input', 'Valve command u in V of {runs}, with the +-10 V input limit (Table 1).'),
    ('detection', 'Fault detection{run}: the detector function V3 (39) against its threshold '
                  'Vr (42) on a log scale; the red band along the top is the alarm I_m = 1 '
                  '(45), the grey shading the time a fault was in force (plant truth) and a '
                  'dashed line the end of an episode (the fault removed). The dash-dot line is '
                  'the onset T_f, the dotted line and the dot the first detection.'),
    ('pressures', 'Chamber pressures{run}: P1 and P2 in MPa as the detector and controller '
                  'received them (eqs (6), (7); measured, with the sensor model), and the '
                  'true values where the plant recorded them.'),
    ('theta', 'Fault estimate{run}: the adaptive estimate theta_hat (47) of the leakage '
              'coefficient against the true C_t and the growing fault C_t eta(t - T_f) (12), '
              'in m^3/(s sqrt(Pa)).'),
    ('leakage', 'Internal leakage{run} in L/min: total leak flow (11), its fault part and the '
                'magnitude of the fault part, and the controller\'s estimate theta_hat '
                'sqrt|P_L|.'),
)
"""What each figure of :func:`plot_run` shows, by file-name prefix."""


def figure_caption(path: str | Path, labels: Sequence[str] = ()) -> str:
    """The caption of a figure written by :func:`plot_run` (what it shows, in words)."""
    stem = Path(path).stem
    runs = ' and '.join(str(lb) for lb in labels) if labels else 'the run'
    for prefix, text in FIGURE_CAPTIONS:
        if stem == prefix or stem.startswith(prefix + '_'):
            label = None
            rest = stem[len(prefix) + 1:]
            for lb in labels:
                if slug(lb) == rest:
                    label = lb
            return text.format(runs=runs, run=f' ({label})' if label else '')
    return stem.replace('_', ' ')


def format_value(value: Any) -> str:
    """Table cell text for a metric value."""
    if value is None:
        return '-'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f'{value:.6g}'
    return str(value)


def _flatten(d: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    out = {}
    for key, value in d.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            out.update(_flatten(value, name + '.'))
        elif isinstance(value, (list, tuple)) and len(value) > 8:
            out[name] = f'[{len(value)} items]'
        else:
            out[name] = value
    return out


def metrics_rows(metrics: Mapping[str, dict]) -> tuple[list[str], dict[str, dict]]:
    """(keys, {label: flat metrics}) with the union of keys in first-seen order."""
    flat = {label: _flatten(m) for label, m in metrics.items()}
    keys = []
    for m in flat.values():
        keys += [k for k in m if k not in keys]
    return keys, flat


def readable_rows(metrics: Mapping[str, dict], difference: bool = False
                  ) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of the declared metrics (:mod:`hydro_ftc.core.metric_names`) present in
    any run: quantity, unit, one column per run [, the difference], definition. Empty rows when
    no key is declared.

    The difference (``difference`` and two runs) is the second run minus the first - the
    compared run minus the baseline, as ``compare BAG_A BAG_B`` and ``simulate`` (NRC the
    baseline, FTC compared) order them - with its sign and, where a direction is declared,
    which is better: ``-9.821 (FTC better)`` (:meth:`MetricName.difference`)."""
    from ..core.metric_names import RUN_METRICS
    labels = list(metrics)
    header = ['quantity', 'unit'] + [str(lb) for lb in labels]
    diff = difference and len(labels) == 2
    if diff:
        header.append(f'difference {labels[1]} - {labels[0]}')
    header.append('definition')
    rows = []
    for decl in RUN_METRICS:
        if not any(decl.key in m for m in metrics.values()):
            continue
        row = [decl.name, decl.unit or '-'] + [decl.text(metrics[lb].get(decl.key))
                                              for lb in labels]
        if diff:
            a, b = (metrics[lb].get(decl.key) for lb in labels)
            row.append(decl.difference(a, b, str(labels[1])))
        rows.append(row + [decl.definition])
    return header, rows


def episode_rows(episodes: Sequence[dict]) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of ``metrics['episodes']`` (one row per fault episode)."""
    from ..core.metric_names import EPISODE_METRICS
    header = ['#'] + [d.label for d in EPISODE_METRICS]
    rows = []
    for i, ep in enumerate(episodes, 1):
        rows.append([str(i)] + [d.text(ep.get(d.key)) for d in EPISODE_METRICS])
    return header, rows


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    lines += ['| ' + ' | '.join(r) + ' |' for r in rows]
    return '\n'.join(lines)


def _html_table(header: Sequence[str], rows: Sequence[Sequence[str]], cls: str | None = None
                ) -> str:
    th = ''.join(f'<th>{html.escape(h)}</th>' for h in header)
    body = ''.join('<tr>' + ''.join(f'<td>{html.escape(c)}</td>' for c in r) + '</tr>'
                   for r in rows)
    attr = f' class="{cls}"' if cls else ''
    return (f'<div class="scroll"><table{attr}><thead><tr>{th}</tr></thead>'
            f'<tbody>{body}</tbody></table></div>')


def _section_tables(content: Any) -> tuple[list[str], list[list[str]]] | None:
    """(header, rows) of a dict section, or None for text."""
    if isinstance(content, dict):
        flat = _flatten(content)
        return ['key', 'value'], [[k, format_value(v)] for k, v in flat.items()]
    if isinstance(content, (list, tuple)) and content and isinstance(content[0], dict):
        header = list(content[0].keys())
        return header, [[format_value(row.get(h)) for h in header] for row in content]
    return None


class Preformatted(str):
    """Section content shown as it is, in a copyable block (``<pre>``; a fenced block in
    report.md): a YAML parameter file, a command line."""


def _html_text(content: Any) -> str:
    """Prose as paragraphs (wrapped, never cut off); several lines as a list; a
    :class:`Preformatted` text as a code block."""
    if isinstance(content, Preformatted):
        return f'<pre class="copy"><code>{html.escape(str(content))}</code></pre>'
    lines = [ln for ln in str(content).split('\n') if ln.strip()]
    if len(lines) == 1:
        return f'<p>{html.escape(lines[0])}</p>'
    return '<ul>' + ''.join(f'<li>{html.escape(ln)}</li>' for ln in lines) + '</ul>'


def _md_sections(sections: list[tuple[str, Any]]) -> list[str]:
    md = []
    for heading, content in sections:
        md += [f'## {heading}', '']
        tab = _section_tables(content)
        if tab:
            md += [_md_table(*tab), '']
        elif isinstance(content, Preformatted):
            md += ['```', str(content).rstrip('\n'), '```', '']
        else:
            md += [str(content), '']
    return md


def _html_sections(sections: list[tuple[str, Any]]) -> list[str]:
    parts = []
    for heading, content in sections:
        parts.append(f'<h2>{html.escape(str(heading))}</h2>')
        tab = _section_tables(content)
        parts.append(_html_table(*tab) if tab else _html_text(content))
    return parts


def _sections(extra_sections: Any) -> list[tuple[str, Any]]:
    if not extra_sections:
        return []
    if isinstance(extra_sections, dict):
        return list(extra_sections.items())
    return list(extra_sections)


_CSS = ('body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;'
        'line-height:1.4}table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid '
        '#bbb;padding:3px 8px;text-align:right;vertical-align:top}td:first-child,'
        'th:first-child{text-align:left}td:last-child{text-align:left}'
        'th:last-child{text-align:left}table.readable td:last-child{color:#555;font-size:85%;'
        'max-width:28em}'
        '.scroll{overflow-x:auto}p,li{overflow-wrap:anywhere}'
        '.verdict{background:#eef5ee;border-left:5px solid #3a7d44;padding:0.4em 1em}'
        '.verdict li{margin:0.3em 0}.warnings{background:#fdf3e1;border-left:5px solid '
        '#c77c02;padding:0.4em 1em}figure{margin:1em 0}figcaption{color:#333;'
        'font-size:92%;max-width:60em}'
        'img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}pre{background:#f4f4f4;'
        'padding:0.5em;white-space:pre-wrap}details{margin:1em 0}summary{cursor:pointer;'
        'font-weight:bold}')


def write_report(out_dir: str | Path, title: str, metrics: Mapping[str, dict],
                 figures: Iterable[Any], extra_sections: Any = None, verdict: Any = None,
                 difference: bool = False, lead_sections: Any = None,
                 warnings: Sequence[str] | None = None) -> Path:
    """Write ``report.md`` and ``report.html`` (PNGs embedded as data URIs) into ``out_dir``.

    ``metrics`` is ``{label: metrics dict}``. The report shows, in this order: the ``verdict``
    (a list of sentences, or ``{label: sentences}``; see :mod:`hydro_ftc.analysis.verdict`), the
    ``warnings`` (what the numbers below must be read with: a partial run, gaps), the
    declared metrics with readable names, units and definitions (:func:`readable_rows`; with
    ``difference`` and two runs a difference column), the fault episodes of
    ``metrics[label]['episodes']`` when present, the figures (paths, or ``(path, caption)``)
    with captions saying what they show, the ``extra_sections`` (``{heading: content}`` or a
    list of ``(heading, content)``; content text, a dict (key/value table) or a list of dicts
    (table)), and last, collapsed, every raw key of ``metrics.json`` ("All metrics"; nested
    dicts flattened to dotted keys). Metrics with no declared key (e.g. a campaign overview) are
    shown as the raw table, open. ``lead_sections`` (the same forms) come right after the
    verdict, before the metrics (what a reader acts on: design-threshold's choice and ranked
    evidence). Returns the path of report.html.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    keys, flat = metrics_rows(metrics)
    labels = list(flat)
    raw_header = ['metric'] + [str(lb) for lb in labels]
    raw_rows = [[k] + [format_value(flat[lb].get(k)) for lb in labels] for k in keys]
    read_header, read_rows = readable_rows(metrics, difference)
    # a figure is a path, or (path, caption) when its writer says what it shows
    captions = {str(Path(f[0])): f[1] for f in figures if isinstance(f, tuple)}
    figures = [Path(f[0] if isinstance(f, tuple) else f) for f in figures]
    sections = _sections(extra_sections)
    lead = _sections(lead_sections)
    verdict_items: list[tuple[str | None, list]]  # (label or None, sentences)
    if isinstance(verdict, dict):
        verdict_items = [(str(lb), list(v)) for lb, v in verdict.items()]
    else:
        verdict_items = [(None, list(verdict))] if verdict else []
    episodes = [(lb, m['episodes']) for lb, m in metrics.items()
                if isinstance(m, dict) and m.get('episodes')]

    md = [f'# {title}', '']
    if verdict_items:
        md += ['## Verdict', '']
        for lb, lines in verdict_items:
            if lb:
                md += [f'**{lb}**', '']
            md += [f'- {ln}' for ln in lines] + ['']
    if warnings:
        md += ['## Warnings', ''] + [f'- {w}' for w in warnings] + ['']
    md += _md_sections(lead)
    if read_rows:
        md += ['## Results', '', _md_table(read_header, read_rows), '']
    else:
        md += ['## Metrics', '', _md_table(raw_header, raw_rows), '']
    for lb, eps in episodes:
        md += [f'## Fault episodes ({lb})', '', _md_table(*episode_rows(eps)), '']
    md += ['## Figures', '']
    for f in figures:
        rel = f.name if f.parent.resolve() == out_dir.resolve() else str(f)
        md += [f'![{f.stem}]({rel})', '',
               f'*{captions.get(str(f)) or figure_caption(f, labels)}*', '']
    md += _md_sections(sections)
    if read_rows:
        md += ['## All metrics (raw keys of metrics.json)', '',
               _md_table(raw_header, raw_rows), '']
    (out_dir / 'report.md').write_text('\n'.join(md))

    parts = [f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>{html.escape(title)}'
             f'</title><style>{_CSS}</style></head><body>', f'<h1>{html.escape(title)}</h1>']
    if verdict_items:
        parts.append('<section class="verdict" id="verdict"><h2>Verdict</h2>')
        for lb, lines in verdict_items:
            if lb:
                parts.append(f'<h3>{html.escape(lb)}</h3>')
            parts.append('<ul>' + ''.join(f'<li>{html.escape(ln)}</li>' for ln in lines)
                         + '</ul>')
        parts.append('</section>')
    if warnings:
        parts.append('<section class="warnings" id="warnings"><h2>Warnings</h2><ul>'
                     + ''.join(f'<li>{html.escape(w)}</li>' for w in warnings)
                     + '</ul></section>')
    parts += _html_sections(lead)
    if read_rows:
        parts += ['<h2>Results</h2>', _html_table(read_header, read_rows, 'readable')]
    else:
        parts += ['<h2>Metrics</h2>', _html_table(raw_header, raw_rows)]
    for lb, eps in episodes:
        parts += [f'<h2>Fault episodes ({html.escape(str(lb))})</h2>',
                  _html_table(*episode_rows(eps))]
    parts.append('<h2>Figures</h2>')
    for f in figures:
        data = base64.b64encode(f.read_bytes()).decode('ascii')
        cap = captions.get(str(f)) or figure_caption(f, labels)
        parts.append(f'<figure><img alt="{html.escape(cap)}" '
                     f'src="data:image/png;base64,{data}"><figcaption>{html.escape(cap)}'
                     f'</figcaption></figure>')
    parts += _html_sections(sections)
    if read_rows:
        parts += ['<details id="all-metrics"><summary>All metrics (raw keys of metrics.json)'
                  '</summary>', _html_table(raw_header, raw_rows), '</details>']
    parts.append('</body></html>')
    path = out_dir / 'report.html'
    path.write_text('\n'.join(parts))
    return path
