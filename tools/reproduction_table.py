"""Paper vs. ours table for docs/reproduction.md: every scenario of a set, NRC and FTC.

    .venv/bin/python tools/reproduction_table.py [--set ideal|realistic] [--duration 30]
"""
import argparse
import itertools
import multiprocessing as mp
import sys

from hydro_ftc.core.params import load_scenario, package_root
from hydro_ftc.core.simulator import simulate

PAPER = {'fault_free': 'never', 'case1': '6.00 s', 'case2': '6.33 s', 'case3': 'never'}
PAPER_LEAK = {'case1': '38 L/min (60 % of 63)'}


def run_one(job):
    folder, case, ctl, duration = job
    path = package_root() / 'config' / 'scenarios' / folder / f'{case}.yaml'
    return case, ctl, simulate(load_scenario(path, {'design.controller': ctl,
                                                    'sim.duration_s': duration}))[1]


def fmt(x, spec):
    return '-' if x is None else format(x, spec)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument('--set', choices=('ideal', 'realistic'), default='ideal')
    ap.add_argument('--duration', type=float, default=30.0)
    args = ap.parse_args(argv)
    folder = 'ideal' if args.set == 'ideal' else ''
    jobs = [(folder, c, k, args.duration) for c, k in
            itertools.product(PAPER, ('nrc', 'ftc'))]
    with mp.Pool(2) as pool:
        res = pool.map(run_one, jobs)
    print('| case | ctrl | detection (paper) | detection (ours) | max leak L/min (paper) | '
          'max leak L/min (ours, total / fault) | max abs u V | theta_hat end / C_t | '
          'rms z1 last 5 s mm |')
    print('|---|---|---|---|---|---|---|---|---|')
    for case, ctl, m in res:
        det = fmt(m['first_detection_s'], '.4f') if m['first_detection_s'] is not None else 'never'
        th = (f"{m['theta_hat_final']:.4g} / {m['ct_true']:.3g}" if ctl == 'ftc' else '0 (NRC)')
        print(f"| {case} | {ctl.upper()} | {PAPER[case]} | {det} | {PAPER_LEAK.get(case, '-')} | "
              f"{m['max_leak_flow_lpm']:.2f} / {m['max_fault_leak_flow_lpm']:.2f} | "
              f"{m['max_abs_u_v']:.2f} | {th} | {fmt(m['rms_z1_m_last5'] * 1e3, '.3f')} |")


if __name__ == '__main__':
    sys.exit(main())
