"""Benchmark (not a test): does the compiled core pay behind ``hydro-ftc simulate``?

Each figure is measured in a fresh process (what a user's ``hydro-ftc simulate`` is), as CPU
seconds of that process (``time.process_time``: import, set-up, compile or cache load, run):

* ``python``: :func:`hydro_ftc.core.simulator.simulate` of the scenario with the Python steps
  (``compiled=False``; its default is the compiled steps, ``engine.compiled_by_default``);
* ``compiled, cold cache``: :func:`hydro_ftc.core.batch.simulate_compiled` with an empty numba
  cache (a temporary ``XDG_CACHE_HOME``): the first run after an install or a core change;
* ``compiled, warm cache``: the same again with the cache the cold run wrote.

Per scenario it prints the run alone (``run_s``) and the whole process (``process_s``).

    .venv/bin/python benchmarks/bench_simulate_compiled.py [SCENARIO.yaml] [--duration S]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r'''
import json, sys, time
c0 = time.process_time()
from hydro_ftc.core.params import load_scenario
path, duration, which = sys.argv[1], float(sys.argv[2]), sys.argv[3]
s = load_scenario(path, {'sim.duration_s': duration})
runs = []
for controller in ('ftc', 'nrc'):   # what `hydro-ftc simulate` runs without --controller
    sc = load_scenario(path, {'sim.duration_s': duration, 'design.controller': controller})
    r0 = time.process_time()
    if which == 'python':
        from hydro_ftc.core.simulator import simulate
        simulate(sc, compiled=False)
    else:
        from hydro_ftc.core.batch import simulate_compiled
        simulate_compiled(sc)
    runs.append(time.process_time() - r0)
print(json.dumps({'runs_s': runs, 'process_s': time.process_time() - c0}))
'''


def child(which, scenario, duration, env):
    out = subprocess.run([sys.executable, '-c', CHILD, str(scenario), str(duration), which],
                         env=env, cwd=ROOT, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('scenario', nargs='?', default=str(ROOT / 'config/scenarios/case2.yaml'))
    ap.add_argument('--duration', type=float, default=20.0, help='sim.duration_s (s)')
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, XDG_CACHE_HOME=cache)
        rows = [('python', child('python', args.scenario, args.duration, env)),
                ('compiled, cold cache', child('compiled', args.scenario, args.duration, env)),
                ('compiled, warm cache', child('compiled', args.scenario, args.duration, env))]
    print(f'{Path(args.scenario).name}, {args.duration:g} s simulated, FTC then NRC, '
          'CPU seconds of one fresh process')
    print(f'{"":22s} {"run FTC":>9s} {"run NRC":>9s} {"process":>9s}')
    for name, r in rows:
        ftc, nrc = r['runs_s']
        print(f'{name:22s} {ftc:9.3f} {nrc:9.3f} {r["process_s"]:9.3f}')


if __name__ == '__main__':
    main()
