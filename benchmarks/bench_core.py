"""Benchmark of the pure core (not a test): prints figures, asserts nothing.

* wall time of a 20 s Case 2 scenario (FTC) through simulator.simulate(), Python steps and
  compiled steps (``compiled=False`` / ``True``);
* CPU microseconds per 1 ms control period of each stage holder - the nodes' path:
  engine.PlantStage sample + apply, ControllerStage.compute, DetectorStage.update (with the
  isolation) - with the Python steps and with the numba-compiled ones (the same code objects,
  batch.compiled_core, called through their entry points), interleaved round by round so
  that the ratio is of one moment (time.process_time over ``--samples`` periods, min of
  ``--rounds``);
* ``--startup``: the start-up of the three holders in a new process (import, build, first
  sample of each - what a node pays before its first sample), Python and compiled, the
  compiled one with an empty numba cache (first run) and again with the cache it left.

    .venv/bin/python benchmarks/bench_core.py [--rounds 5] [--samples 5000] [--startup]
"""
import argparse
import os
import subprocess
import sys
import tempfile
import time

from hydro_ftc.core.engine import ControllerStage, DetectorStage, PlantStage
from hydro_ftc.core.params import load_scenario, package_root
from hydro_ftc.core.simulator import simulate


def per_period_us(scenario, compiled, n):
    """(plant, controller, detector) CPU us per period of the stage holders."""
    plant = PlantStage(scenario, compiled=compiled)
    plant.sample(0)  # the compiled entry points are resolved on the first call
    t0 = time.process_time()
    for k in range(n):
        plant.sample(k)
        plant.apply(2.0 if (k // 200) % 2 else -2.0, command_sample=k)
    t_plant = time.process_time() - t0
    plant = PlantStage(scenario, compiled=compiled)
    states = []
    for k in range(n):
        states.append(plant.sample(k)[0])
        plant.apply(1.0, command_sample=k)
    ctl = ControllerStage(scenario, compiled=compiled)
    det = DetectorStage(scenario, compiled=compiled)
    ctl.compute(states[0], False)
    det.update(states[0])
    det = DetectorStage(scenario, compiled=compiled)
    t0 = time.process_time()
    for state in states:
        ctl.compute(state, True)
    t_ctl = time.process_time() - t0
    t0 = time.process_time()
    for state in states:
        det.update(state)
    t_det = time.process_time() - t0
    return tuple(1e6 * x / n for x in (t_plant, t_ctl, t_det))


STARTUP = """
import time
t0 = time.perf_counter()
from hydro_ftc.core.engine import ControllerStage, DetectorStage, PlantStage
from hydro_ftc.core.params import load_scenario
s = load_scenario()
p, c, d = PlantStage(s), ControllerStage(s), DetectorStage(s)
state, _ = p.sample(0)
d.update(state)
cmd, _ = c.compute(state, False)
p.apply(cmd.u_v, command_sample=0)
print(time.perf_counter() - t0)
"""


def startup_s(compiled, cache):
    """Seconds from the first import to the first sample through all three holders."""
    env = dict(os.environ, HYDRO_FTC_COMPILED='1' if compiled else '0', XDG_CACHE_HOME=cache)
    out = subprocess.run([sys.executable, '-c', STARTUP], env=env, check=True,
                         capture_output=True, text=True).stdout
    return float(out.split()[-1])


def startup():
    with tempfile.TemporaryDirectory() as cache:
        python = startup_s(False, cache)
        first = startup_s(True, cache)
        cached = min(startup_s(True, cache) for _ in range(3))
    print(f'start-up of the three holders in a new process (import to first sample): Python '
          f'{python:.2f} s; compiled, empty numba cache {first:.1f} s, cached {cached:.2f} s')


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--rounds', type=int, default=5)
    ap.add_argument('--samples', type=int, default=5000)
    ap.add_argument('--startup', action='store_true',
                    help='also the start-up of the holders (new processes, a fresh cache)')
    args = ap.parse_args(argv)
    if args.startup:
        startup()
    path = package_root() / 'config' / 'scenarios' / 'case2.yaml'
    s = load_scenario(path, {'sim.duration_s': 20.0})
    simulate(load_scenario(path, {'sim.duration_s': 0.01}), compiled=True)  # entry points
    walls = {False: [], True: []}
    for _ in range(3):
        for compiled in (False, True):
            walls[compiled].append(simulate(s, compiled=compiled)[1]['wall_seconds'])
    print(f'20 s Case 2 scenario (1 kHz, {s.plant.substeps} RK4 substeps), simulate() wall, min '
          f'of 3: Python {min(walls[False]):.3f} s, compiled {min(walls[True]):.3f} s '
          f'(x{min(walls[False]) / min(walls[True]):.1f})')
    best = {False: [float('inf')] * 3, True: [float('inf')] * 3}
    for _ in range(args.rounds):
        for compiled in (False, True):
            us = per_period_us(s, compiled, args.samples)
            best[compiled] = [min(a, b) for a, b in zip(best[compiled], us)]
    print(f'CPU us per 1 ms period of the stage holders (min of {args.rounds} interleaved rounds '
          f'of {args.samples} periods):')
    print(f'  {"stage":<11}{"Python":>9}{"compiled":>10}{"ratio":>8}')
    for i, name in enumerate(('plant', 'controller', 'detector')):
        py, co = best[False][i], best[True][i]
        print(f'  {name:<11}{py:9.1f}{co:10.1f}{py / co:8.1f}')
    py, co = sum(best[False]), sum(best[True])
    print(f'  {"total":<11}{py:9.1f}{co:10.1f}{py / co:8.1f}')


if __name__ == '__main__':
    main()
