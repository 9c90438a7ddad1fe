# ruff: noqa: F821
# (the stage loops below name functions and columns of the compiled table, hydro_ftc.core.batch)
"""Where the time of a campaign run goes (``bench_campaign.py --profile``): each compiled stage
called alone over the samples of a recorded run (the same compiled functions as the loop, from
hydro_ftc.core.batch.compiled_core), then the Python around the loop per run (expansion,
arguments and noise, metrics, table row) and the start of a worker process. Prints ns per
sample (min of 5 repetitions) and ms per run; a figure, not a test."""
from __future__ import annotations

import math
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


COLUMNS = {'C_T': 't_s', 'C_Y': 'y_m', 'C_V': 'v_mps', 'C_A': 'a_mps2', 'C_P1': 'p1_pa',
           'C_P2': 'p2_pa', 'C_XV': 'xv_a', 'C_HELD': 'held_command_sample', 'C_YT': 'y_true_m',
           'C_VT': 'v_true_mps', 'C_P1T': 'p1_true_pa', 'C_P2T': 'p2_true_pa',
           'C_UA': 'u_applied_v', 'C_IM': 'i_m'}
"""Trace columns the loops below read (globals of their compiled copies)."""


def loop(cfg, noise, out):
    return run_compiled(cfg, noise, out)


def plant(cfg, tr, noise, n):
    acc = 0.0
    for k in range(n):
        x = (tr[k, C_YT], tr[k, C_VT], tr[k, C_P1T], tr[k, C_P2T], tr[k, C_XV], 0.0)
        acc += rk4_step(tr[k, C_T], x, tr[k, C_UA], cfg.period_s, cfg.plant, cfg.fault)[0]
    return acc


def sample(cfg, tr, noise, n):
    acc = 0.0
    est = initial_estimator_state()
    for k in range(n):
        x = (tr[k, C_YT], tr[k, C_VT], tr[k, C_P1T], tr[k, C_P2T], tr[k, C_XV], 0.0)
        state, truth, est = plant_sample(
            cfg.plant, cfg.fault, cfg.sensors, cfg.sensors_on, cfg.period_s, k, x,
            tr[k, C_UA], float(k - 1), False, noise[k], est)
        acc += state[2] + truth[3]
    return acc


def detector(cfg, tr, noise, n):
    mem = initial_detector_state(0.0)
    acc = 0.0
    for k in range(n):
        ref = reference(cfg.trajectory, tr[k, C_T])
        st = StateRecord(float(k), tr[k, C_T], tr[k, C_Y], tr[k, C_V], tr[k, C_A], tr[k, C_P1],
                         tr[k, C_P2], tr[k, C_XV], tr[k, C_HELD])
        o, mem = detector_update(cfg.design, cfg.detector, mem, ref, tr[k, C_T], st, False)
        acc += o[0]
    return acc


def controller(cfg, tr, noise, n):
    mem = ControllerMemory(0.0, 0)
    acc = 0.0
    for k in range(n):
        ref = reference(cfg.trajectory, tr[k, C_T])
        st = StateRecord(float(k), tr[k, C_T], tr[k, C_Y], tr[k, C_V], tr[k, C_A], tr[k, C_P1],
                         tr[k, C_P2], tr[k, C_XV], tr[k, C_HELD])
        c, _, mem = controller_step(cfg.design, ref, st, mem, tr[k, C_IM] > 0.5, cfg.period_s)
        acc += c[2]
    return acc


def isolation(cfg, tr, noise, n):
    ist = initial_isolation_state()
    acc = 0
    for k in range(n):
        acc += isolation_update(cfg.isolation, ist, tr[k, C_T], tr[k, C_Y], tr[k, C_V],
                                tr[k, C_P1], tr[k, C_P2], tr[k, C_XV])
    return acc


def noise_only(cfg, tr, noise, n):
    acc = 0.0
    est = initial_estimator_state()
    for k in range(n):
        r = measure(cfg.sensors, cfg.period_s, tr[k, C_YT], tr[k, C_VT], 0.0, tr[k, C_P1T],
                    tr[k, C_P2T], noise[k], est)
        acc += r[0]
    return acc



def _harness():
    """The stage loops over a recorded trace ``tr`` (by name) and the whole loop."""
    return {'plant: rk4_step (2 substeps, 8 derivatives)': plant,
            'plant: plant_sample (acceleration, measurement, truth)': sample,
            '  of it the sensor model (measure)': noise_only,
            'detector: reference + detector_update': detector,
            'controller: reference + controller_step': controller,
            'isolation: isolation_update': isolation}, loop


def _best(f, reps=5):
    f()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def profile(duration_s: float = 20.0) -> None:
    import numba

    from hydro_ftc.campaign.expand import build_scenarios, expand
    from hydro_ftc.campaign.table import ResultsTable, columns_for, indices
    from hydro_ftc.core import batch, topics
    from hydro_ftc.core.metrics import compute_metrics
    from hydro_ftc.core.params import load_scenario

    import bench_campaign as bc
    print(f'core warm-up (compile or cache load): {bc.warm_up():.2f} s', flush=True)
    core = batch.compiled_core()
    s = load_scenario(ROOT / 'config/scenarios/case2.yaml',
                      {'sim.duration_s': duration_s, **bc.GOOD, 'fault.ct': 3e-8})
    n = s.n_samples
    cfg, noise = batch.compiled_arguments(s)
    out = np.empty((n, batch.N_FIELDS), order='F')
    core['run_compiled'](cfg, noise, out)
    tr = np.ascontiguousarray(out)
    stages, loop = _harness()
    table = dict(core)
    table.update({k: topics.TRACE_FIELDS.index(v) for k, v in COLUMNS.items()})
    jit = {name: numba.njit(types.FunctionType(f.__code__, table, f.__name__))
           for name, f in stages.items()}
    jloop = numba.njit(types.FunctionType(loop.__code__, table, loop.__name__))
    print(f'compiled loop, one {duration_s:g} s run ({n} samples, good sensors, C_t 3e-8; '
          f'ns per sample, min of 5):')
    total = _best(lambda: jloop(cfg, noise, out)) / n * 1e9
    print(f'  {"the whole loop (run_compiled: loop_step + trace row)":58s} {total:7.0f}')
    for name, f in jit.items():
        ns = _best(lambda f=f: f(cfg, tr, noise, n)) / n * 1e9
        print(f'  {name:58s} {ns:7.0f}')
    # Python per run
    spec = bc._spec(40, duration_s, 16)
    t0 = time.perf_counter()
    runs = expand(spec)
    scen = build_scenarios(spec, runs)
    t_build = (time.perf_counter() - t0) / len(runs)
    info = {'t_f_s': s.fault.t_f_s, 'ct': s.fault.ct, 'period_s': s.sim.control_period_s}

    def metrics():
        trace = {name: out[:, i] for i, name in enumerate(topics.TRACE_FIELDS)}
        return compute_metrics(trace, info)
    m = metrics()
    t_args = _best(lambda: batch.compiled_arguments(s))
    rng = np.random.Generator(np.random.PCG64(1))
    t_noise = _best(lambda: rng.standard_normal((n, 5)))
    t_metrics = _best(metrics)
    t_idx = _best(lambda: indices(m, s))
    with tempfile.TemporaryDirectory() as tmp:
        tab = ResultsTable(tmp, columns_for(list(spec.varied_keys) + ['sensor.seed']), 'x')
        tab.open()
        row = {'run_index': 0, 'point': 0, 'rep': 0, 'run_id': 'x', 'label': None,
               **runs[0].values, **indices(m, scen[0])}
        t_row = _best(lambda: tab.append([row]))
        tab.close()
    run_ms = total * n * 1e-6
    print(f'Python per run (ms; the loop itself {run_ms:.1f} ms):')
    for name, t in (('expansion + validated scenario (expand, build_scenarios)', t_build),
                    ('compiled_arguments (configs + noise)', t_args),
                    ('  of it the noise (standard_normal, n x 5)', t_noise),
                    ('metrics (compute_metrics of the trace)', t_metrics),
                    ('table indices', t_idx), ('table row (append, flush)', t_row)):
        print(f'  {name:58s} {t * 1e3:7.2f}')
    code = ('import time; t0 = time.perf_counter(); import bench_campaign as bc; bc.warm_up(); '
            'print(time.perf_counter() - t0)')
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, '-c', code], cwd=Path(__file__).parent,
                         capture_output=True, text=True, check=True)
    print(f'a new process: import + load the compiled core + one sample: '
          f'{float(res.stdout.split()[-1]):.2f} s ({time.perf_counter() - t0:.2f} s with the '
          f'interpreter start)')
    if not math.isfinite(total):
        raise SystemExit(1)
