"""Convergence study of the plant integration (docs/convergence.md).

Varies the RK4 substeps per 1 ms control period and the orifice regularisation width and prints
detection times (Cases 1, 2; realistic 1 kHz scenarios, FTC) and Case 1 max leak flow, against
the finest setting as reference.

    .venv/bin/python tools/convergence_study.py [--duration 8]
"""
import argparse
import itertools
import multiprocessing as mp
import sys

from hydro_ftc.core.params import load_scenario, package_root
from hydro_ftc.core.simulator import simulate

SUBSTEPS = (1, 2, 4, 8, 16, 32)
REGS = (1e2, 1e3, 1e4, 1e5)


def run_one(job):
    case, n, reg, duration = job
    path = package_root() / 'config' / 'scenarios' / f'{case}.yaml'
    s = load_scenario(path, {'plant.substeps': n, 'plant.orifice_reg_pa': reg,
                             'sim.duration_s': duration})
    _, m = simulate(s)
    return case, n, reg, m


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument('--duration', type=float, default=8.0)
    args = ap.parse_args(argv)
    jobs = [(c, n, 1e4, args.duration) for c, n in itertools.product(('case1', 'case2'), SUBSTEPS)]
    jobs += [(c, 32, r, args.duration) for c, r in itertools.product(('case1', 'case2'), REGS)
             if r != 1e4]
    with mp.Pool(2) as pool:
        res = pool.map(run_one, jobs)
    by = {(c, n, r): m for c, n, r, m in res}
    ref1 = by[('case1', 32, 1e4)]
    ref2 = by[('case2', 32, 1e4)]
    print('| substeps | reg Pa | h us | case1 detect s | d vs ref ms | case2 detect s '
          '| d vs ref ms | case1 max leak L/min | case2 rms z1 last 5 s um | wall s (case1) |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    for (c, n, r), m in sorted(by.items(), key=lambda kv: (kv[0][2], kv[0][1])):
        if c != 'case1':
            continue
        m2 = by[('case2', n, r)]
        d1 = (m['first_detection_s'] - ref1['first_detection_s']) * 1e3
        d2 = (m2['first_detection_s'] - ref2['first_detection_s']) * 1e3
        print(f"| {n} | {r:g} | {1000 / n:.1f} | {m['first_detection_s']:.3f} | {d1:+.0f} | "
              f"{m2['first_detection_s']:.3f} | {d2:+.0f} | {m['max_leak_flow_lpm']:.2f} | "
              f"{m2['rms_z1_m_last5'] * 1e6:.3f} | {m['wall_seconds']:.2f} |")


if __name__ == '__main__':
    sys.exit(main())
