"""Benchmark of the pure core (not a test): prints figures, asserts nothing.

* wall time of a 20 s realistic scenario (Case 2, FTC) through simulator.simulate();
* CPU microseconds per 1 ms control period for the plant, controller and detector stage
  holders separately (engine.PlantStage sample + apply, ControllerStage.compute,
  DetectorStage.update with isolation; time.process_time over many periods).

    .venv/bin/python benchmarks/bench_core.py
"""
import time

from hydro_ftc.core.params import load_scenario, package_root
from hydro_ftc.core.engine import ControllerStage, DetectorStage, PlantStage
from hydro_ftc.core.simulator import simulate


def per_period_us(scenario, n=5000):
    """CPU us per period of each stage holder's step (the nodes' path)."""
    plant = PlantStage(scenario)
    t0 = time.process_time()
    for k in range(n):
        plant.sample(k)
        plant.apply(2.0 if (k // 200) % 2 else -2.0, command_sample=k)
    t_plant = time.process_time() - t0
    plant = PlantStage(scenario)
    states = []
    for k in range(n):
        states.append(plant.sample(k)[0])
        plant.apply(1.0, command_sample=k)
    ctl, det = ControllerStage(scenario), DetectorStage(scenario)
    t0 = time.process_time()
    for state in states:
        ctl.compute(state, True)
    t_ctl = time.process_time() - t0
    t0 = time.process_time()
    for state in states:
        det.update(state)
    t_det = time.process_time() - t0
    return tuple(1e6 * x / n for x in (t_plant, t_ctl, t_det))


def main():
    path = package_root() / 'config' / 'scenarios' / 'case2.yaml'
    s = load_scenario(path, {'sim.duration_s': 20.0})
    walls = []
    for _ in range(3):
        _, m = simulate(s)
        walls.append(m['wall_seconds'])
    print(f'20 s Case 2 scenario (1 kHz, {s.plant.substeps} RK4 substeps): wall '
          f'min {min(walls):.3f} s, max {max(walls):.3f} s (target <= 1 s)')
    pl, ct, de = per_period_us(s)
    print(f'CPU per 1 ms period: plant {pl:.1f} us, controller {ct:.1f} us, detector {de:.1f} us,'
          f' total {pl + ct + de:.1f} us (target <= 150 us)')


if __name__ == '__main__':
    main()
