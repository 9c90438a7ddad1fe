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
   search resumes).
3. *Choice*: among the settings with P_D >= probability, the fewest runs with a false alarm
   (P_FA), then the shortest median raw violation time (V3 > Vr, before persistence) of the
   fault-free runs and then their smallest median max V3/Vr (the margin left), then the
   shortest median detection delay. Exit 0 with a setting, 1 if none qualifies.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import yaml

from ..core.params import SPECS, ParameterError, defaults_file, package_root, parse_assignment
from .spec import SpecError, parse_spec

PROG = 'hydro-ftc design-threshold'
DEFAULT_DELTA_Q = (3600.0, 7200.0, 14400.0)
DEFAULT_EPS3 = (2.5e4, 1.0e5, 4.0e5)
DEFAULT_PERSISTENCE = (0.0, 0.005, 0.02)
SEARCH_KEYS = ('design.delta_q', 'design.eps3', 'detector.persistence_s')


def _floats(text, name):
    try:
        vals = [float(x) for x in text.split(',') if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'{name}: expected comma-separated numbers, got '
                                         f'{text!r}') from None
    if not vals:
        raise argparse.ArgumentTypeError(f'{name}: empty list')
    return vals


def _parser():
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n')[0])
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
    eng.add_argument('--workers', type=int, default=1)
    eng.add_argument('--scheduler', metavar='ADDRESS')
    ap.add_argument('--core', choices=('batch', 'reference'), default=None)
    ap.add_argument('--out', help='output directory (default out/design_threshold/<L>lpm)')
    ap.add_argument('--quiet', action='store_true')
    return ap


def _noise(assignments):
    out = {}
    for a in assignments:
        key = a.split('=', 1)[0].strip()
        if not key.startswith('sensor.'):
            a = 'sensor.' + a.strip()
        k, v = parse_assignment(a)
        out[k] = v
    return out


def calibrate_ct(leak_lpm, base_values, base_path, core=None, tol=0.01, max_iter=6):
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


def evaluate(rows, within, probability):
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
        fa = [r for r in rs if r['false_alarm']]
        pre_h = sum(min(r['t_f_s'], r['sim_seconds']) if r['faulty'] else r['sim_seconds']
                    for r in rs) / 3600.0
        e = dict(zip(SEARCH_KEYS, key))
        e.update({'runs': len(rs), 'P_D': len(det) / len(faulty) if faulty else None,
                  'P_FA': len(fa) / len(rs), 'false_alarms_per_h': len(fa) / pre_h,
                  'median_delay_s': delays[len(delays) // 2] if delays else None,
                  'fault_free_median_v3_over_vr': margin[len(margin) // 2] if margin else None,
                  'fault_free_raw_violation_s': raw[len(raw) // 2] if raw else None,
                  'rms_z1_m_last5': _median([r['rms_z1_m_last5'] for r in faulty])})
        e['qualifies'] = e['P_D'] is not None and e['P_D'] + 1e-12 >= probability
        out.append(e)

    def rank(e):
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


def _median(xs):
    xs = sorted(x for x in xs if x is not None)
    return xs[len(xs) // 2] if xs else None


def _fmt(v):
    if v is None:
        return '-'
    if isinstance(v, bool):
        return 'yes' if v else 'no'
    if isinstance(v, float):
        return f'{v:.4g}'
    return str(v)


def evidence_text(evidence):
    cols = list(SEARCH_KEYS) + ['runs', 'P_D', 'P_FA', 'false_alarms_per_h', 'median_delay_s',
                                'fault_free_raw_violation_s', 'fault_free_median_v3_over_vr',
                                'rms_z1_m_last5', 'qualifies']
    rows = [[_fmt(e[c]) for c in cols] for e in evidence]
    width = [max(len(c), *(len(r[i]) for r in rows)) for i, c in enumerate(cols)]
    lines = ['  '.join(c.rjust(w) for c, w in zip(cols, width))]
    lines += ['  '.join(v.rjust(w) for v, w in zip(r, width)) for r in rows]
    return '\n'.join(lines)


def main(argv=None):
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
    reps = args.reps if args.reps is not None else (20 if any(noise.values()) else 1)
    fixed = {'sim.duration_s': args.duration, 'fault.mu': args.mu, 'fault.t_f_s': args.t_f,
             **extra, **noise}
    out = Path(args.out or Path('out') / 'design_threshold' / f'{args.leak_lpm:g}lpm')
    out.mkdir(parents=True, exist_ok=True)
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
               'figures': {'detection_within_s': args.within, 'probability': args.probability}}
        spec_path = out / 'design_spec.yaml'
        spec_path.write_text(yaml.safe_dump(doc, sort_keys=False))
        spec = parse_spec(doc, str(spec_path), base_dir=out)
        from .runner import CampaignInterrupted, run_campaign
        from .table import read_table
        summary = run_campaign(spec, out, workers=args.workers, scheduler=args.scheduler,
                               progress=None if args.quiet else sys.stderr, core=args.core)
    except (ParameterError, SpecError) as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 2
    except CampaignInterrupted as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 130
    _, rows = read_table(out)
    evidence = evaluate(rows, args.within, args.probability)
    choice = evidence[0] if evidence and evidence[0]['qualifies'] else None
    result = {'leak_lpm': args.leak_lpm, 'ct': ct, 'ct_leak_lpm': leak, 'mu': args.mu,
              'noise': noise, 'repetitions': reps, 'within_s': args.within,
              'probability': args.probability, 'choice': choice, 'evidence': evidence,
              'spec': str(spec_path), 'report': summary.get('report')}
    (out / 'design_threshold.json').write_text(json.dumps(result, indent=1) + '\n')
    print(f'leak {args.leak_lpm:g} L/min (C_t {ct:.4g}, mu {args.mu:g} 1/s), '
          f'{reps} repetition(s), P_D within {args.within:g} s >= {args.probability:g}:')
    print(evidence_text(evidence))
    if choice is None:
        print(f'no setting detects {args.leak_lpm:g} L/min with P_D >= {args.probability:g} '
              f'within {args.within:g} s; widen the candidates or accept a longer window')
        return 1
    print('choice: ' + ', '.join(f'{k} = {choice[k]:g}' for k in SEARCH_KEYS)
          + f' (P_FA {choice["P_FA"]:.3g}, median delay {_fmt(choice["median_delay_s"])} s)')
    print(f'evidence: {out / "design_threshold.json"}, table {out / "results.csv"}, '
          f'report {summary.get("report")}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
