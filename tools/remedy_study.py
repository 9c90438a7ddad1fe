"""Trade-off study of remedies for the realistic 1 kHz setting (docs/remedies.md).

For each candidate set of overrides, runs fault_free, case1, case2, case3 (NRC and FTC share
the detector until the first alarm, so the detection figures are the FTC run's) and prints
false-alarm time, max V3/Vr without fault, detection delays and whether Case 3 alarms.

    .venv/bin/python tools/remedy_study.py [--duration 30] [--set-base KEY=VALUE ...]
"""
import argparse
import itertools
import json
import multiprocessing as mp
import sys
from pathlib import Path

from hydro_ftc.core.params import load_scenario, package_root
from hydro_ftc.core.simulator import simulate

CASES = ('fault_free', 'case1', 'case2', 'case3')

CANDIDATES = {
    'scenario defaults': None,
    'paper (none)': {},
    'persistence 5 ms': {'detector.persistence_s': 0.005},
    'persistence 15 ms': {'detector.persistence_s': 0.015},
    'persistence 30 ms': {'detector.persistence_s': 0.030},
    'S_f atan slope 300': {'design.sf_slope_spm': 300.0},
    'S_f atan slope 100': {'design.sf_slope_spm': 100.0},
    'S_f atan slope 50': {'design.sf_slope_spm': 50.0},
    'S_f atan slope 20': {'design.sf_slope_spm': 20.0},
    'S_f tanh slope 77 (v_s)': {'design.sf_shape': 'tanh', 'design.sf_slope_spm': 77.0},
    'model acceleration': {'design.acceleration': 'model'},
    'slope 50 + persistence 5 ms': {'design.sf_slope_spm': 50.0, 'detector.persistence_s': 0.005},
    'slope 100 + persistence 10 ms': {'design.sf_slope_spm': 100.0,
                                      'detector.persistence_s': 0.010},
    'slope 20 + persistence 5 ms': {'design.sf_slope_spm': 20.0, 'detector.persistence_s': 0.005},
    'slope 20 + persistence 20 ms': {'design.sf_slope_spm': 20.0,
                                     'detector.persistence_s': 0.020},
    'slope 50 + persistence 30 ms': {'design.sf_slope_spm': 50.0,
                                     'detector.persistence_s': 0.030},
    'slope 50 + eps2 2e4': {'design.sf_slope_spm': 50.0, 'design.eps2': 2.0e4},
    'slope 20 + eps2 2e4': {'design.sf_slope_spm': 20.0, 'design.eps2': 2.0e4},
    'slope 20 + eps2 1e5 + persistence 5 ms': {'design.sf_slope_spm': 20.0, 'design.eps2': 1.0e5,
                                               'detector.persistence_s': 0.005},
    'slope 20 + eps2 2e5 + persistence 5 ms': {'design.sf_slope_spm': 20.0, 'design.eps2': 2.0e5,
                                               'detector.persistence_s': 0.005},
    'slope 20 + eps2 3e5 + persistence 5 ms': {'design.sf_slope_spm': 20.0, 'design.eps2': 3.0e5,
                                               'detector.persistence_s': 0.005},
    'slope 50 + eps2 2e4 + persistence 5 ms': {'design.sf_slope_spm': 50.0, 'design.eps2': 2.0e4,
                                               'detector.persistence_s': 0.005},
}


def run_one(job):
    label, overrides, case, folder, duration = job
    path = package_root() / 'config' / 'scenarios' / folder / f'{case}.yaml'
    if overrides is None:  # the scenario file as it is
        overrides = {}
    else:  # undo the scenario's remedies: the Table 2 values, then the candidate's
        overrides = {'design.sf_slope_spm': 900.0, 'design.eps2': 1.0, 'design.sf_shape': 'atan',
                     'detector.persistence_s': 0.0, **overrides}
    scen = load_scenario(path, {**overrides, 'sim.duration_s': duration,
                                'design.controller': 'ftc'})
    _, m = simulate(scen)
    return label, case, m


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument('--duration', type=float, default=30.0)
    ap.add_argument('--ideal', action='store_true', help='use config/scenarios/ideal')
    ap.add_argument('--only', action='append', default=[], help='candidate labels to run')
    ap.add_argument('--json', default=None)
    args = ap.parse_args(argv)
    folder = 'ideal' if args.ideal else ''
    cands = {k: v for k, v in CANDIDATES.items() if not args.only or k in args.only}
    jobs = [(lab, ov, case, folder, args.duration)
            for (lab, ov), case in itertools.product(cands.items(), CASES)]
    with mp.Pool(2) as pool:
        results = pool.map(run_one, jobs)
    table = {}
    for label, case, m in results:
        table.setdefault(label, {})[case] = m
    hdr = ('remedy', 'false alarm s', 'max V3/Vr (no fault)', 'case1 delay ms',
           'case2 detect s', 'case3 alarm s', 'case2 theta rel err')
    print('| ' + ' | '.join(hdr) + ' |')
    print('|' + '---|' * len(hdr))
    for label in cands:
        r = table[label]
        d1 = r['case1']['detection_delay_s']
        d2 = r['case2']['first_detection_s']
        c3 = r['case3']['first_detection_s']
        th = r['case2']['theta_hat_rel_error']
        row = (label, f"{r['fault_free']['alarm_time_total_s']:.3f}",
               f"{r['fault_free']['max_v3_over_vr']:.3g}",
               '-' if d1 is None else f'{d1 * 1e3:.1f}',
               '-' if d2 is None else f'{d2:.3f}',
               'never' if c3 is None else f'{c3:.3f}',
               '-' if th is None else f'{th * 100:.1f} %')
        print('| ' + ' | '.join(row) + ' |')
    if args.json:
        Path(args.json).write_text(json.dumps(table, indent=1, default=str))


if __name__ == '__main__':
    sys.exit(main())
