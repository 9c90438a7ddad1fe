"""Benchmark of the pure core (not a test): prints figures, asserts nothing.

* wall time of a 20 s realistic scenario (Case 2, FTC) through simulator.simulate();
* CPU microseconds per 1 ms control period for plant, controller and detector separately
  (time.process_time over many periods, at the configured substeps).

    .venv/bin/python benchmarks/bench_core.py
"""
import time

from hydro_ftc.core.params import load_scenario, package_root
from hydro_ftc.core.engine import ControllerStage, DetectorStage, PlantStage
from hydro_ftc.core.simulator import simulate


def build_components(scenario):
    plant, ctl, det = PlantStage(scenario), ControllerStage(scenario), DetectorStage(scenario)
    return plant.plant, ctl.controller, det.detector, ctl.trajectory


def per_period_us(scenario, n=5000):
    plant, controller, detector, _ = build_components(scenario)
    T = scenario.sim.control_period_s
    states = []
    t0 = time.process_time()
    for k in range(n):  # noqa: B007
        plant.step(2.0 if (k // 200) % 2 else -2.0, T)
    t_plant = time.process_time() - t0
    plant, controller, detector, _ = build_components(scenario)
    for k in range(n):
        plant.step(1.0, T)
        states.append((k * T,) + plant.measurement())
    t0 = time.process_time()
    for t, y, v, a, p1, p2, _ in states:
        controller.compute(t, y, v, a, p1, p2, True)
    t_ctl = time.process_time() - t0
    t0 = time.process_time()
    for t, y, v, _a, p1, p2, _ in states:
        detector.update(t, y, v, p1, p2)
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
