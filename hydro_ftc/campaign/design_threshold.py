"""``hydro-ftc design-threshold --leak-lpm L [--noise KEY=VALUE ...]``: the detector/design
setting (``design.delta_q``, ``design.eps3``, ``detector.persistence_s``) that detects a leak
of L L/min with P_D >= 0.95 within 1 s and the fewest false alarms (Remark 10), found by a
campaign, with the evidence table.

1. *Leak -> C_t*: the leak size is the max fault leak flow of a run (the campaign's leak
   axis). It is nearly proportional to C_t, so C_t is found by scaling from a first guess
   until the run's max fault leak is within 1 % of L (2-4 noise-free runs at the base design).
2. *Campaign*: grid delta_q x eps3 x persistence x {fault-free, C_t(L)} x repetitions (noise
   seeds), written as ``DIR/design_spec.yaml`` and run by the campaign runner into ``DIR`` (so
   ``hydro-ftc campaign DIR/design_spec.yaml --out DIR`` reproduces the table; an interrupted
   search resumes). Common random numbers: every candidate setting sees the same noise seeds
   (``common_noise`` of the spec), so settings are compared on the same measurements.
3. *Choice* (:func:`evaluate`): among the settings with P_D >= probability within the window,
   the fewest runs with a false alarm (P_FA), then the shortest median raw violation time
   (V3 > Vr, before persistence) of the fault-free runs, then their smallest median max
   V3/Vr (over t >= 1 s: the margin left), then the shortest median detection delay, then
   the highest P_D. Exit 0 with a setting, 1 if none qualifies. The choice is printed first,
   as a ``ros__parameters`` YAML block and as ``--set`` options, and heads the report.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, Sequence

import yaml

from ..core.params import SPECS, ParameterError, defaults_file, package_root, parse_assignment
from .statistics import false_alarm_stats
from .spec import SpecError, parse_spec

PROG = 'hydro-ftc design-threshold'
DEFAULT_DELTA_Q = (3600.0, 7200.0, 14400.0)
DEFAULT_EPS3 = (2.5e4, 1.0e5, 4.0e5)
DEFAULT_PERSISTENCE = (0.0, 0.005, 0.02)
SEARCH_KEYS = ('design.delta_q', 'design.eps3', 'detector.persistence_s')
RANKING = ('Ranking: a setting qualifies if its P_D (share of the faulty runs detected within '
           'the window) >= the required probability. Qualifying settings are ranked by (1) the '
           'fewest runs with a false alarm (P_FA), (2) the shortest median time with V3 > Vr '
           'in the fault-free runs (the bare test, before persistence), (3) the smallest '
           'median peak V3/Vr of the fault-free runs (t >= 1 s; the margin left), (4) the '
           'shortest median detection delay, (5) the highest P_D. Every setting sees the same '
           'noise seeds (common random numbers).')
COLUMNS = (
    ('design.delta_q', 'delta_q, the bound of the lumped disturbance in the design (N/s)'),
    ('design.eps3', 'eps3, the robust-term parameter of step 3 (N^2/s); eps = eps2 + eps3 '
                    'sets Vr (42)'),
    ('detector.persistence_s', 'persistence: V3 > Vr must hold this long to raise I_m (s)'),
    ('runs', 'runs of the setting (faulty + fault-free, x repetitions)'),
    ('P_D', 'share of the faulty runs detected within the window'),
    ('P_FA', 'share of all runs with a false alarm (I_m = 1 with no fault in force)'),
    ('false_alarms_per_h', 'runs with a false alarm / hours at risk (fault-free time up to '
                           'the first false alarm)'),
    ('fa_per_h_upper95', 'one-sided 95 % upper bound of that rate (0 events: 2.996 / hours)'),
    ('median_delay_s', 'median detection delay of the detected faulty runs (s)'),
    ('fault_free_raw_violation_s', 'median time with V3 > Vr in the fault-free runs (s)'),
    ('fault_free_median_v3_over_vr', 'median of the fault-free runs\' peak V3/Vr over '
                                     't >= 1 s'),
    ('rms_z1_m_last5', 'median RMS tracking error over the last 5 s of the faulty runs (m)'),
    ('qualifies', 'P_D >= the required probability'),
)
"""The evidence table's columns and what each means (printed with --help and in the report)."""
HEADERS = {'design.delta_q': 'delta_q (N/s)', 'design.eps3': 'eps3 (N²/s)',
           'detector.persistence_s': 'persistence (s)', 'runs': 'runs', 'P_D': 'P_D',
           'P_FA': 'P_FA', 'false_alarms_per_h': 'false alarms (1/h)',
           'fa_per_h_upper95': 'false alarms, 95 % upper bound (1/h)',
           'median_delay_s': 'median detection delay (s)',
           'fault_free_raw_violation_s': 'fault-free time V3 > Vr (s)',
           'fault_free_median_v3_over_vr': 'fault-free peak V3/Vr',
           'rms_z1_m_last5': 'RMS z1, last 5 s (mm)', 'qualifies': 'qualifies'}
"""The report table's header of each evidence column (name and unit)."""


def _floats(text: str, name: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(',') if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'{name}: expected comma-separated numbers, got '
                                         f'{text!r}') from None
    if not vals:
        raise argparse.ArgumentTypeError(f'{name}: empty list')
    return vals


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Find the detector/design setting (design.delta_q, design.eps3, '
                    'detector.persistence_s) that detects a leak of L L/min with P_D >= '
                    '0.95 within 1 s and the fewest false alarms (Remark 10), by a campaign '
                    'over the candidates; prints the choice as YAML and --set options, then '
                    'the evidence table.',
        epilog=RANKING + '\n\nColumns:\n' + '\n'.join(f'  {k}: {d}' for k, d in COLUMNS))
    ap.add_argument('--leak-lpm', type=float, required=True, help='leak to detect (L/min)')
    ap.add_argument('--noise', action='append', default=[], metavar='KEY=VALUE',
                    help='measurement model, e.g. --noise noise_p1_pa=2e4 (sensor.* keys; '
                         'repeat)')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='any other scenario override (repeat)')
    ap.add_argument('--base', default=None,
                    help='base scenario (default config/scenarios/case2.yaml: realistic 1 kHz)')
    ap.add_argument('--mu', type=float, default=10.0, help='fault rate mu (1/s), default 10')
    ap.add_argument('--t-f', type=float, default=6.0, help='fault time T_f (s), default 6')
    ap.add_argument('--duration', type=float, default=8.0, help='run length (s), default 8')
    ap.add_argument('--delta-q', type=lambda t: _floats(t, '--delta-q'),
                    default=list(DEFAULT_DELTA_Q), help='candidates (N/s), comma-separated')
    ap.add_argument('--eps3', type=lambda t: _floats(t, '--eps3'),
                    default=list(DEFAULT_EPS3), help='candidates (N^2/s), comma-separated')
    ap.add_argument('--persistence', type=lambda t: _floats(t, '--persistence'),
                    default=list(DEFAULT_PERSISTENCE), help='candidates (s), comma-separated')
    ap.add_argument('--reps', type=int, default=None,
                    help='repetitions (noise seeds) per setting; default 1 without noise, 20 '
                         'with')
    ap.add_argument('--seed', type=int, default=1, help='campaign seed')
    ap.add_argument('--within', type=float, default=1.0, help='detection window (s)')
    ap.add_argument('--probability', type=float, default=0.95, help='required P_D')
    eng = ap.add_mutually_exclusive_group()
    eng.add_argument('--workers', type=int, default=1,
                     help='processes on this machine (default 1: in this process; each worker '
                          'loads the compiled core once)')
    eng.add_argument('--scheduler', metavar='ADDRESS',
                     help='Dask distributed scheduler, e.g. tcp://127.0.0.1:8786')
    ap.add_argument('--core', choices=('batch', 'reference'), default=None,
                    help='batch: the compiled core (default); reference: simulate() per run')
    ap.add_argument('--out', help='output directory (default out/design_threshold/<L>lpm)')
    ap.add_argument('--quiet', action='store_true', help='no progress lines')
    return ap


def _noise(assignments: Sequence[str]) -> dict[str, Any]:
    out = {}
    for a in assignments:
        key = a.split('=', 1)[0].strip()
        if not key.startswith('sensor.'):
            a = 'sensor.' + a.strip()
        k, v = parse_assignment(a)
        out[k] = v
    return out


def calibrate_ct(leak_lpm: float, base_values: dict, base_path: str | Path,
                 core: str | None = None, tol: float = 0.01, max_iter: int = 6
                 ) -> tuple[float, float, list]:
    """C_t whose run (noise-free, base design) has a max fault leak of ``leak_lpm`` L/min;
    returns (C_t, measured leak, [(C_t, leak), ...])."""
    from ..core.params import load_scenario
    from .runner import default_core, run_batch
    core = core or default_core()
    quiet = {k: 0.0 for k in SPECS if k.startswith('sensor.noise_') or k.startswith(
        'sensor.bias_') or k.startswith('sensor.quant_')}
    ct = 1.0e-7
    hist = []
    hi = SPECS['fault.ct'].hi
    for _ in range(max_iter):
        scen = load_scenario(base_path, {**base_values, **quiet, 'fault.ct': ct})
        leak = run_batch([scen], core)[0]['max_fault_leak_flow_lpm'] or 0.0
        hist.append((ct, leak))
        if leak > 0 and abs(leak - leak_lpm) <= tol * leak_lpm:
            break
        if leak <= 0:
            ct *= 10
        elif len(hist) >= 2 and hist[-2][1] > 0 and hist[-2][0] != ct and hist[-2][1] != leak:
            (c0, l0), (c1, l1) = hist[-2], hist[-1]
            slope = math.log(l1 / l0) / math.log(c1 / c0)
            ct = c1 * (leak_lpm / l1) ** (1.0 / slope if slope > 0.1 else 1.0)
        else:
            ct = ct * leak_lpm / leak
        ct = float(f'{min(ct, hi):.6g}')
    best = min(hist, key=lambda h: abs(h[1] - leak_lpm))
    return best[0], best[1], hist


def evaluate(rows: list[dict], within: float, probability: float) -> list[dict]:
    """Evidence per setting (list of dicts, ranked: the first is the choice if it qualifies)."""
    groups = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in SEARCH_KEYS), []).append(r)
    out = []
    for key, rs in groups.items():
        faulty = [r for r in rs if r['faulty']]
        free = [r for r in rs if not r['faulty']]
        det = [r for r in faulty if r['detected'] and r['detection_delay_s'] is not None
               and r['detection_delay_s'] <= within + 1e-12]
        delays = sorted(r['detection_delay_s'] for r in faulty if r['detected'])
        margin = sorted(r['max_v3_over_vr'] for r in free if r['max_v3_over_vr'] is not None)
        raw = sorted(r['raw_violation_time_s'] for r in free
                     if r['raw_violation_time_s'] is not None)
        fa = false_alarm_stats(rs)
        e = dict(zip(SEARCH_KEYS, key))
        e.update({'runs': len(rs), 'P_D': len(det) / len(faulty) if faulty else None,
                  'P_FA': fa['P_FA'], 'false_alarms_per_h': fa['per_h'],
                  'fa_per_h_upper95': fa['per_h_upper'], 'exposure_h': fa['exposure_h'],
                  'median_delay_s': delays[len(delays) // 2] if delays else None,
                  'fault_free_median_v3_over_vr': margin[len(margin) // 2] if margin else None,
                  'fault_free_raw_violation_s': raw[len(raw) // 2] if raw else None,
                  'rms_z1_m_last5': _median([r['rms_z1_m_last5'] for r in faulty])})
        e['qualifies'] = e['P_D'] is not None and e['P_D'] + 1e-12 >= probability
        out.append(e)

    def rank(e: dict) -> tuple:
        inf = math.inf
        return (not e['qualifies'], e['P_FA'],
                e['fault_free_raw_violation_s'] if e['fault_free_raw_violation_s'] is not None
                else inf,
                e['fault_free_median_v3_over_vr'] if e['fault_free_median_v3_over_vr']
                is not None else inf,
                e['median_delay_s'] if e['median_delay_s'] is not None else inf,
                -(e['P_D'] or 0.0))
    out.sort(key=rank)
    return out


def _median(xs: list) -> Any:
    xs = sorted(x for x in xs if x is not None)
    return xs[len(xs) // 2] if xs else None


def _fmt(v: Any) -> str:
    if v is None:
        return '-'
    if isinstance(v, bool):
        return 'yes' if v else 'no'
    if isinstance(v, float):
        return f'{v:.4g}'
    return str(v)


def evidence_text(evidence: list[dict]) -> str:
    cols = [k for k, _ in COLUMNS]
    rows = [[_fmt(e[c]) for c in cols] for e in evidence]
    width = [max(len(c), *(len(r[i]) for r in rows)) for i, c in enumerate(cols)]
    lines = ['  '.join(c.rjust(w) for c, w in zip(cols, width))]
    lines += ['  '.join(v.rjust(w) for v, w in zip(r, width)) for r in rows]
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if not args.leak_lpm > 0 or not math.isfinite(args.leak_lpm):
        print(f'{PROG}: --leak-lpm {args.leak_lpm}: must be > 0', file=sys.stderr)
        return 2
    if args.duration < args.t_f + args.within:
        print(f'{PROG}: --duration {args.duration:g} must be >= --t-f + --within '
              f'({args.t_f + args.within:g} s)', file=sys.stderr)
        return 2
    try:
        noise = _noise(args.noise)
        extra = dict(parse_assignment(a) for a in args.set)
    except ParameterError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 2
    base = Path(args.base) if args.base else package_root() / 'config' / 'scenarios' / \
        'case2.yaml'
    if not base.is_file():
        base = Path(defaults_file())
    noisy = any(v for k, v in noise.items() if k != 'sensor.seed')
    reps = args.reps if args.reps is not None else (20 if noisy else 1)
    for w in design_warnings(noisy, reps):
        print(f'{PROG}: warning: {w}', file=sys.stderr)
    fixed = {'sim.duration_s': args.duration, 'fault.mu': args.mu, 'fault.t_f_s': args.t_f,
             **extra, **noise}
    out = Path(args.out or Path('out') / 'design_threshold' / f'{args.leak_lpm:g}lpm')
    from ..output import (EXIT_OUTPUT, WRITE_ERRNOS, OutputError, check_workdir, write_error,
                          write_text)
    from .cli import WORK_ENTRIES
    try:
        check_workdir(out, inputs=[base], entries=WORK_ENTRIES + (
            'design_spec.yaml', 'design_threshold.json'))
        out.mkdir(parents=True, exist_ok=True)
    except OutputError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return EXIT_OUTPUT
    except OSError as exc:
        print(f'{PROG}: {write_error(out, exc)}', file=sys.stderr)
        return EXIT_OUTPUT
    log = (lambda *a: None) if args.quiet else (lambda m: print(m, file=sys.stderr))
    try:
        ct, leak, hist = calibrate_ct(args.leak_lpm, fixed, base, core=args.core)
        log(f'{PROG}: leak {args.leak_lpm:g} L/min -> C_t = {ct:.6g} (max fault leak '
            f'{leak:.4g} L/min; tries {", ".join(f"{c:.3g}->{lk:.3g}" for c, lk in hist)})')
        doc = {'name': f'design_threshold_{args.leak_lpm:g}lpm',
               'description': f'{PROG} --leak-lpm {args.leak_lpm:g}',
               'base': str(base.resolve()), 'set': fixed, 'seed': args.seed,
               'repetitions': reps, 'batch_size': 8,
               'grid': {'design.delta_q': args.delta_q, 'design.eps3': args.eps3,
                        'detector.persistence_s': args.persistence, 'fault.ct': [0.0, ct]},
               'common_noise': list(SEARCH_KEYS),
               'figures': {'detection_within_s': args.within, 'probability': args.probability}}
        spec_path = out / 'design_spec.yaml'
        spec_path.write_text(yaml.safe_dump(doc, sort_keys=False))
        spec = parse_spec(doc, str(spec_path), base_dir=out)
        from .runner import CampaignInterrupted, run_campaign
        from .table import read_table
        summary = run_campaign(spec, out, workers=args.workers, scheduler=args.scheduler,
                               progress=None if args.quiet else sys.stderr, core=args.core,
                               report=False)
    except (ParameterError, SpecError) as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 2
    except CampaignInterrupted as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 130
    except OutputError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return EXIT_OUTPUT
    except OSError as exc:
        if exc.errno not in WRITE_ERRNOS:
            raise
        print(f'{PROG}: {write_error(out, exc)}', file=sys.stderr)
        return EXIT_OUTPUT
    _, rows = read_table(out)
    evidence = evaluate(rows, args.within, args.probability)
    choice = evidence[0] if evidence and evidence[0]['qualifies'] else None
    head = (f'leak {args.leak_lpm:g} L/min (C_t {ct:.4g}, mu {args.mu:g} 1/s), {reps} '
            f'repetition(s), P_D within {args.within:g} s >= {args.probability:g}')
    if choice is None:
        verdict = [f'{head}: no setting qualifies; widen the candidates or accept a longer '
                   f'window.']
    else:
        verdict = [f'{head}: choice ' + ', '.join(f'{k} = {choice[k]:g}' for k in SEARCH_KEYS)
                   + f' (P_D {choice["P_D"]:.3g}, P_FA {choice["P_FA"]:.3g}, median delay '
                   f'{_fmt(choice["median_delay_s"])} s).',
                   'As --set options: ' + set_line(choice)]
    warn = design_warnings(noisy, reps)
    from ..analysis.plots import Preformatted
    from .report import write_campaign_report
    lead: list[tuple[str, Any]] = (
        [('The choice as a scenario file (ros__parameters; copy it into your YAML)',
          Preformatted(choice_yaml(choice)))] if choice is not None else [])
    lead += [('Evidence (one row per setting, ranked; the first is the choice)', [
                 {HEADERS[k]: _fmt(e[k] * 1e3 if k == 'rms_z1_m_last5' and e[k] is not None
                                   else e[k]) for k, _ in COLUMNS} for e in evidence]),
             ('How the setting is chosen', RANKING),
             ('Evidence columns', {k: d for k, d in COLUMNS})]
    roc = plot_roc(evidence, out / 'figures' / 'roc.png', args.within)
    report = write_campaign_report(
        out, spec, summary, verdict_head=verdict + [f'Warning: {w}' for w in warn],
        sections_head=lead, condition_verdicts=False,
        figures_head=[(roc, ROC_CAPTION.format(within=args.within))] if roc else [])
    summary['report'] = str(report)
    result = {'leak_lpm': args.leak_lpm, 'ct': ct, 'ct_leak_lpm': leak, 'mu': args.mu,
              'noise': noise, 'repetitions': reps, 'within_s': args.within,
              'probability': args.probability, 'choice': choice,
              'set': set_line(choice) if choice else None,
              'yaml': choice_yaml(choice) if choice else None, 'warnings': warn,
              'ranking': RANKING, 'evidence': evidence,
              'spec': str(spec_path), 'report': summary.get('report')}
    write_text(out / 'design_threshold.json', json.dumps(result, indent=1) + '\n', force=True)
    if choice is None:
        print(f'no setting detects {args.leak_lpm:g} L/min with P_D >= {args.probability:g} '
              f'within {args.within:g} s; widen the candidates or accept a longer window')
    else:
        print(f'choice for {head}:')
        print(choice_yaml(choice))
        print(f'--set options: {set_line(choice)}')
        print(f'(P_D {choice["P_D"]:.3g}, P_FA {choice["P_FA"]:.3g}, median delay '
              f'{_fmt(choice["median_delay_s"])} s)')
    print()
    print(RANKING)
    print(evidence_text(evidence))
    print(f'evidence: {out / "design_threshold.json"}, table {out / "results.csv"}, '
          f'report {summary.get("report")}')
    return 0 if choice is not None else 1


ROC_CAPTION = ('Operating points of the candidate settings: detection probability P_D within '
               '{within:g} s of the onset against the false-alarm rate (runs with a false alarm '
               'per hour at risk; the bar reaches the one-sided 95 % upper bound, which for no '
               'false alarm at all is 2.996 / the hours at risk). The circled point is the '
               'choice; up and left is better.')


def plot_roc(evidence: list[dict], path: Path, within: float) -> Path | None:
    """P_D against false alarms per hour, one point per candidate setting (an ROC over the
    threshold candidates), the choice circled; None without a setting with a P_D."""
    pts = [e for e in evidence if e.get('P_D') is not None
           and e.get('false_alarms_per_h') is not None]
    if not pts:
        return None
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    x = [e['false_alarms_per_h'] for e in pts]
    up = [max((e.get('fa_per_h_upper95') or e['false_alarms_per_h'])
              - e['false_alarms_per_h'], 0.0) for e in pts]
    y = [e['P_D'] for e in pts]
    ax.errorbar(x, y, xerr=[[0.0] * len(x), up], fmt='o', ms=4, color='tab:blue', ecolor='0.6',
                elinewidth=0.8, capsize=2, label='candidate setting')
    best = evidence[0]
    if best.get('qualifies'):
        ax.plot([best['false_alarms_per_h']], [best['P_D']], 'o', ms=12, mfc='none',
                mec='tab:red', mew=1.5, label='the choice')
    ax.set_xlabel('false alarms per hour at risk (1/h)')
    ax.set_ylabel(f'P_D within {within:g} s')
    ax.set_ylim(-0.03, 1.05)
    ax.set_xlim(left=-0.02 * max(max(x) + max(up), 1e-9))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc='lower right')
    ax.set_title('detection vs false alarms over the candidates', fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def design_warnings(noisy: bool, reps: int) -> list[str]:
    """Why a choice may not hold (texts; empty if none)."""
    out = []
    if not noisy and reps == 1:
        out.append('no measurement noise and one repetition: each setting is judged on one '
                   'deterministic faulty and one fault-free run (P_D and P_FA are 0 or 1); '
                   'give --noise KEY=VALUE (your sensors) and --reps >= 20 for a choice that '
                   'holds with real measurements')
    elif reps < 20:
        out.append(f'{reps} repetitions: P_D resolves only to 1/{reps}; the 95 % criterion '
                   f'needs >= 20')
    return out


def set_line(choice: dict) -> str:
    """The chosen setting as ``--set`` options (paste after hydro-ftc simulate/run)."""
    return ' '.join(f'--set {k}={choice[k]:g}' for k in SEARCH_KEYS)


def choice_yaml(choice: dict) -> str:
    """The chosen setting as a ``ros__parameters`` YAML block (paste into a scenario file)."""
    nested = {}
    for k in SEARCH_KEYS:
        group, leaf = k.split('.', 1)
        nested.setdefault(group, {})[leaf] = float(choice[k])
    return yaml.safe_dump({'/**': {'ros__parameters': nested}}, sort_keys=False).rstrip()


if __name__ == '__main__':
    sys.exit(main())
