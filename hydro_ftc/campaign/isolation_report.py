"""Isolation figures of a campaign (issue 17): the confusion matrix of true_fault_class vs
isolated_class and the target rates, from the rows of results.csv.

Definitions (every rate is a count over a count, both given; empty when the denominator is 0):

* ``internal_leak_isolated``: runs with an internal leak (true class) isolated as internal_leak,
  over all internal-leak runs (``..._detected``: over those where I_m rose);
* ``misblamed_on_internal_leak``: runs of another fault class isolated as internal_leak, over
  the runs of another fault class where anything was reported (I_m = 1 or a class other than
  none);
* ``paper_blames_internal_leak``: the same runs where the paper's output alone (I_m = 1, then
  theta_hat adapts and reports a leak) blamed an internal leak, over all runs of another class;
* ``fault_free_none``: fault-free runs that end ``none``, over the fault-free runs;
* ``right_class``: faulty runs isolated as their true class, over the faulty runs where anything
  was reported;
* ``bias_friction_from_residuals``: p1_bias / p2_bias / friction runs isolated as themselves, over
  those runs;
* ``median_detection_to_isolation_s``: median of isolation_time_s - first_detection_s over the
  runs detected and isolated as their true class.
"""
from __future__ import annotations

from pathlib import Path
from statistics import median
from typing import Dict, List, Optional

from ..core.isolation import CLASSES

ORDER = CLASSES + ('multiple',)


def _reported(r: dict) -> bool:
    return r.get('first_detection_s') is not None or (r.get('isolated_class') or 'none') != 'none'


def confusion(rows: List[dict]) -> Dict[str, Dict[str, int]]:
    """``{true class: {isolated class: runs}}`` of the rows that have both columns."""
    out: Dict[str, Dict[str, int]] = {}
    for r in rows:
        t, i = r.get('true_fault_class'), r.get('isolated_class')
        if not t or not i:
            continue
        out.setdefault(t, {}).setdefault(i, 0)
        out[t][i] += 1
    return out


def _rate(num: int, den: int) -> Dict[str, object]:
    return {'rate': (num / den) if den else None, 'runs': num, 'of': den}


def rates(rows: List[dict]) -> Dict[str, object]:
    """The target rates of the module docstring."""
    rows = [r for r in rows if r.get('true_fault_class') and r.get('isolated_class')]
    leak = [r for r in rows if r['true_fault_class'] == 'internal_leak']
    leak_det = [r for r in leak if r.get('first_detection_s') is not None]
    other = [r for r in rows if r['true_fault_class'] not in ('internal_leak', 'none',
                                                              'multiple')]
    other_rep = [r for r in other if _reported(r)]
    free = [r for r in rows if r['true_fault_class'] == 'none']
    faulty_rep = [r for r in rows if r['true_fault_class'] not in ('none', 'multiple')
                  and _reported(r)]
    bf = [r for r in rows if r['true_fault_class'] in ('p1_bias', 'p2_bias', 'friction')]
    d2i = [r['isolation_time_s'] - r['first_detection_s'] for r in rows
           if r['true_fault_class'] == r['isolated_class'] and r['true_fault_class'] != 'none'
           and r.get('first_detection_s') is not None and r.get('isolation_time_s') is not None]
    ok = lambda rs: sum(r['isolated_class'] == r['true_fault_class'] for r in rs)  # noqa: E731
    return {
        'internal_leak_isolated': _rate(ok(leak), len(leak)),
        'internal_leak_isolated_detected': _rate(ok(leak_det), len(leak_det)),
        'misblamed_on_internal_leak': _rate(
            sum(r['isolated_class'] == 'internal_leak' for r in other_rep), len(other_rep)),
        'paper_blames_internal_leak': _rate(
            sum(r.get('first_detection_s') is not None for r in other), len(other)),
        'fault_free_none': _rate(sum(r['isolated_class'] == 'none' for r in free), len(free)),
        'right_class': _rate(ok(faulty_rep), len(faulty_rep)),
        'bias_friction_from_residuals': _rate(ok(bf), len(bf)),
        'median_detection_to_isolation_s': median(d2i) if d2i else None,
        'detected_and_isolated_runs': len(d2i),
    }


def rate_lines(r: Dict[str, object]) -> List[str]:
    """The rates as sentences (for the report and the command line)."""
    out = []
    for key, v in r.items():
        if isinstance(v, dict):
            pct = '-' if v['rate'] is None else f"{100.0 * v['rate']:.1f} %"
            out.append(f"{key.replace('_', ' ')}: {pct} ({v['runs']} of {v['of']} runs)")
        elif key == 'median_detection_to_isolation_s':
            out.append(f"median detection to isolation: "
                       f"{'-' if v is None else f'{v:.3f} s'}")
    return out


def draw_confusion(rows: List[dict], path: Path, title: str = 'isolation') -> Optional[Path]:
    """The confusion matrix (rows: true class, columns: isolated class, cells: runs and the
    share of the row) as a PNG; None if no row has the columns."""
    cm = confusion(rows)
    if not cm:
        return None
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    true = [c for c in ORDER if c in cm]
    iso = [c for c in ORDER if any(c in cm[t] for t in cm)]
    # at least 5.2 x 3.4 in: the axis labels and the title fit even for one class
    fig, ax = plt.subplots(figsize=(max(5.2, 2.4 + 1.0 * len(iso)),
                                    max(3.4, 2.0 + 0.6 * len(true))))
    share = [[cm[t].get(i, 0) / max(sum(cm[t].values()), 1) for i in iso] for t in true]
    ax.imshow(share, cmap='Blues', vmin=0.0, vmax=1.0, aspect='auto')
    for a, t in enumerate(true):
        for b, i in enumerate(iso):
            n = cm[t].get(i, 0)
            if n:
                ax.text(b, a, f'{n}\n{100 * share[a][b]:.0f} %', ha='center', va='center',
                        fontsize=7, color='white' if share[a][b] > 0.6 else 'black')
    ax.set_xticks(range(len(iso)), iso, rotation=40, ha='right', fontsize=8)
    ax.set_yticks(range(len(true)), true, fontsize=8)
    ax.set_xlabel('isolated class (end of run)')
    ax.set_ylabel('true fault class (plant truth)')
    ax.set_title(f'{title}: runs per true / isolated class', fontsize=9, wrap=True)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
