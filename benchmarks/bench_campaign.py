"""Campaign throughput: simulated scenario-seconds per wall second vs batch size and vs
workers, through the real campaign path (expansion, hydro_ftc.core.batch.simulate_batch, table),
then the headline run. Prints figures, not a test.

    .venv/bin/python benchmarks/bench_campaign.py [--n 1000] [--duration 20] [--workers 2]
    .venv/bin/python benchmarks/bench_campaign.py --engine-overhead dask   # or ray (any venv)

    .venv/bin/python benchmarks/bench_campaign.py --profile   # where the time of a run goes
    .venv/bin/python benchmarks/bench_campaign.py --skip-sweep --baseline DIR   # DIR: another
        # checkout (git archive); every headline row is run in a new process for both, interleaved

Scenarios: Monte Carlo, noise on (the "good" sensor grade of config/campaigns/realistic.yaml),
random C_t (log-uniform 1e-9..1e-6) and mu (0.5..10), T_f = 6 s. The headline runs the same
scenarios twice, interleaved, with the isolation stage idle (``isolation.warmup_s`` = 100 s,
longer than a run: the stage only filters, no sums, no decision - the loop as before the stage)
and as configured, first with one worker (the figure of one worker process), then with
``--workers``. The last line is exactly
``1000 scenarios x 20 s in W s = R scenario-seconds per second`` (isolation on).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GOOD = {'sensor.noise_y_m': 1e-6, 'sensor.quant_y_m': 1e-6, 'sensor.noise_v_mps': 1e-3,
        'sensor.noise_a_mps2': 0.1, 'sensor.noise_p1_pa': 1e4, 'sensor.noise_p2_pa': 1e4,
        'sensor.quant_p1_pa': 2e3, 'sensor.quant_p2_pa': 2e3}


IDLE_ISOLATION = {'isolation.warmup_s': 100.0}
"""The isolation stage idle over a run (its warm-up longer than the run): the comparison run."""


def _spec(n, duration, batch, seed=1, isolation=True):
    from hydro_ftc.campaign.spec import parse_spec
    reps = 10 if n % 10 == 0 and n >= 10 else 1
    idle = {} if isolation else IDLE_ISOLATION
    return parse_spec({'name': f'bench{n}', 'base': str(ROOT / 'config/scenarios/case2.yaml'),
                       'seed': seed, 'repetitions': reps, 'batch_size': batch,
                       'set': {'sim.duration_s': float(duration), **GOOD, **idle},
                       'random': {'n': n // reps, 'params': {
                           'fault.ct': {'loguniform': [1e-9, 1e-6]},
                           'fault.mu': {'uniform': [0.5, 10.0]}}}}, 'bench.yaml')


def _run(n, duration, batch, workers, scheduler=None, isolation=True):
    from hydro_ftc.campaign.runner import run_campaign
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run_campaign(_spec(n, duration, batch, isolation=isolation), tmp, workers=workers,
                     scheduler=scheduler, progress=None, report=False)
        wall = time.perf_counter() - t0
    return wall, n * duration / wall


_ONE = ('import sys, json; sys.path[:0] = [{root!r}, {root!r} + "/benchmarks"]; '
        'import bench_campaign as bc; bc.warm_up(); '
        'print(json.dumps(bc._run({n}, {d}, {b}, {w}, isolation={iso})))')


def run_in(root, n, duration, batch, workers, isolation):
    """``_run`` of the checkout at ``root`` in a new process (its own hydro_ftc first on the
    path; the compiled core loaded before the clock, as in this process): (wall, rate)."""
    import json
    import subprocess
    code = _ONE.format(root=str(root), n=n, d=float(duration), b=batch, w=workers,
                       iso=isolation)
    env = dict(os.environ, PYTHONPATH=str(root))
    res = subprocess.run([sys.executable, '-c', code], cwd=root, env=env, check=True,
                         capture_output=True, text=True)
    return tuple(json.loads(res.stdout.strip().splitlines()[-1]))


def warm_up():
    """Compile / load the core once in this process (not part of any figure)."""
    from hydro_ftc.core.batch import simulate_batch
    from hydro_ftc.core.params import load_scenario
    t0 = time.perf_counter()
    simulate_batch([load_scenario(ROOT / 'config/scenarios/case2.yaml',
                                  {'sim.duration_s': 0.1, **GOOD})])
    return time.perf_counter() - t0


def engine_overhead(engine, tasks=200):
    """Import time, 2-worker local cluster start, wall per no-op task (batched submit)."""
    t0 = time.perf_counter()
    if engine == 'dask':
        import distributed
        t1 = time.perf_counter()
        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                           host='127.0.0.1', dashboard_address=None,
                                           silence_logs=40)
        client = distributed.Client(cluster)
        t2 = time.perf_counter()
        client.gather(client.map(_noop, range(20), pure=False))
        t3 = time.perf_counter()
        client.gather(client.map(_noop, range(tasks), pure=False))
        t4 = time.perf_counter()
        for i in range(50):
            client.submit(_noop, i, pure=False).result()
        t5 = time.perf_counter()
        client.close()
        cluster.close()
    else:
        import ray
        t1 = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
                 _node_ip_address='127.0.0.1')
        noop = ray.remote(_noop)
        t2 = time.perf_counter()
        ray.get([noop.remote(i) for i in range(20)])
        t3 = time.perf_counter()
        ray.get([noop.remote(i) for i in range(tasks)])
        t4 = time.perf_counter()
        for i in range(50):
            ray.get(noop.remote(i))
        t5 = time.perf_counter()
        ray.shutdown()
    print(f'{engine}: import {t1 - t0:.2f} s, 2-worker local cluster start {t2 - t1:.2f} s, '
          f'first 20 tasks {t3 - t2:.2f} s, {tasks} no-op tasks {1e3 * (t4 - t3) / tasks:.2f} '
          f'ms/task (throughput), round trip {1e3 * (t5 - t4) / 50:.2f} ms/task (latency)')


def _noop(x):
    return x


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--n', type=int, default=1000, help='scenarios of the headline run')
    ap.add_argument('--duration', type=float, default=20.0, help='simulated s per scenario')
    ap.add_argument('--workers', type=int, default=min(2, os.cpu_count() or 1),
                    help='workers of the headline run')
    ap.add_argument('--batch', type=int, default=None, help='batch size of the headline run '
                                                            '(default: the best measured)')
    ap.add_argument('--sweep-n', type=int, default=32, help='scenarios per sweep point')
    ap.add_argument('--sweep-duration', type=float, default=10.0)
    ap.add_argument('--batch-sizes', default='1,4,16,64')
    ap.add_argument('--skip-sweep', action='store_true')
    ap.add_argument('--engine-overhead', choices=('dask', 'ray'))
    ap.add_argument('--profile', action='store_true', help='per-stage profile of one run '
                                                           '(benchmarks/bench_campaign_profile.py)')
    ap.add_argument('--baseline', type=Path, help='another checkout: each headline row runs '
                                                  'for it and for this one, interleaved, each '
                                                  'in a new process')
    args = ap.parse_args()
    if args.engine_overhead:
        engine_overhead(args.engine_overhead)
        return 0
    if args.profile:
        sys.path.insert(0, str(ROOT))
        from bench_campaign_profile import profile
        profile(args.duration)
        return 0
    sys.path.insert(0, str(ROOT))
    print(f'core warm-up (compile or cache load): {warm_up():.2f} s', flush=True)
    best = args.batch
    if not args.skip_sweep:
        n, d = args.sweep_n, args.sweep_duration
        rates = {}
        for b in [int(x) for x in args.batch_sizes.split(',')]:
            wall, rate = _run(n, d, b, 1)
            rates[b] = rate
            print(f'batch size {b:4d}, 1 worker : {n} x {d:g} s in {wall:6.2f} s = '
                  f'{rate:8.1f} scenario-seconds per second', flush=True)
        best = best or max(rates, key=rates.get)
        for w in sorted({1, 2, args.workers}):
            wall, rate = _run(n, d, best, w)
            print(f'batch size {best:4d}, {w} worker{"s" if w > 1 else " "}: {n} x {d:g} s in '
                  f'{wall:6.2f} s = {rate:8.1f} scenario-seconds per second', flush=True)
    best = best or 16
    print(f'(headline: batch size {best}, noise on; load average before: '
          f'{os.getloadavg()[0]:.2f})', flush=True)
    one = max(args.n // 4, 1)
    trees = [('', None)] if args.baseline is None else [('baseline: ', args.baseline.resolve()),
                                                         ('this:     ', ROOT)]
    for w, n in ((1, one), (args.workers, args.n)):
        for iso in (False, True):
            for label, root in trees:
                wall, rate = (_run(n, args.duration, best, w, isolation=iso) if root is None
                              else run_in(root, n, args.duration, best, w, iso))
                what = 'isolation on  ' if iso else 'isolation idle'
                print(f'{label}{what}, {w} worker{"s" if w > 1 else " "}: {n} x '
                      f'{args.duration:g} s in {wall:6.1f} s = {rate:7.0f} scenario-seconds per '
                      f'second' + (f' ({rate / w:.0f} per worker)' if w > 1 else
                                   ' (one process)'), flush=True)
    print(f'(load average after: {os.getloadavg()[0]:.2f})')
    print(f'{args.n} scenarios x {args.duration:g} s in {wall:.1f} s = {rate:.0f} '
          f'scenario-seconds per second')
    return 0


if __name__ == '__main__':
    sys.exit(main())
