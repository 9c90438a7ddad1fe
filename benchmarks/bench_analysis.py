"""Benchmark of ``hydro-ftc analyze`` on a long bag (prints figures; not a test).

Generates a 1 kHz bag of ``--minutes`` (default 60: 3.6 M samples) with
:class:`hydro_ftc.bag.writer.BagWriter` (no graph): every sample /clock, /hydro/state,
/hydro/command, /hydro/detector_status, /hydro/residual; /hydro/controller_status and
/hydro/plant_truth in batches of 10; /hydro/fault_flag on change; a fault injected at 40 % of
the run (truth rows switch ct_true 0 -> 4.5e-7 with t_f_s = the injection time). Then runs
``python -m hydro_ftc.app.cli analyze BAG`` (with figures, and ``--no-plots``) in a child process
and reports its wall time and peak RSS (``os.wait4`` rusage of that child). Target: < 60 s and
< 1 GB for the hour. ``--decode-only`` times the CDR decoders instead (pure
:mod:`hydro_ftc.bag.cdr`, ``decode_rows_bulk``, rclpy, mcap-ros2-support if importable).

    .venv/bin/python benchmarks/bench_analysis.py --minutes 60 [--dir /tmp/bench_analysis]
"""
import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / 'test'))

from hydro_ftc.bag import cdr  # noqa: E402
from hydro_ftc.core import topics  # noqa: E402
from hydro_ftc.bag.writer import BagWriter  # noqa: E402
from hydro_ftc.core.params import load_scenario, with_overrides  # noqa: E402

BATCH = 10
CT = 4.5e-7


def synthetic_block(k, T, t_inj):
    """Trace-like columns for sample indices ``k`` (a smooth, plausible run)."""
    t = k * T
    f = {'sample': k.astype(float), 't_s': t}
    s = np.sin(2 * np.pi * t)
    for i, name in enumerate(topics.TRACE_FIELDS[2:]):
        f[name] = 1e-3 * (i + 1) * s + 1e-6 * np.cos(7 * t + i)
    fault = t >= t_inj
    f['ct_true'] = np.where(fault, CT, 0.0)
    f['t_f_s'] = np.where(fault, t_inj, 6.0)
    f['v3'] = np.abs(f['v3']) + np.where(fault, 10.0, 0.0)
    f['vr'] = np.abs(f['vr']) + 1.0
    f['i_m'] = (t >= t_inj + 0.5).astype(float)
    f['raw_violation'] = f['i_m']
    f['mu_true'] = np.full(len(k), 10.0)
    return f


def generate(run_dir, minutes):
    scen = with_overrides(load_scenario(), {'sim.duration_s': minutes * 60.0})
    from analysis_helpers import params_yaml
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / 'params.yaml').write_text(params_yaml(scen))
    T = scen.sim.control_period_s
    n = scen.n_samples
    t_inj = round(0.4 * n) * T
    period_ns = int(round(T * 1e9))
    codecs = {r.topic: cdr.RawCodec(r.fields) for r in topics.RECORDS if not r.batched}
    qos = {'history': 'keep_last', 'depth': 100, 'reliability': 'reliable',
           'durability': 'volatile'}
    t0 = time.perf_counter()
    flag = None
    with BagWriter(run_dir / 'bag', compression='zstd') as bag:
        for r in topics.RECORDS:
            bag.add_topic(r.topic, 'std_msgs/msg/Float64MultiArray', qos)
        bag.add_topic(topics.CLOCK, 'rosgraph_msgs/msg/Clock', qos)
        bag.add_topic(topics.RESIDUAL, 'std_msgs/msg/Float64', qos)
        bag.add_topic(topics.FAULT_FLAG, 'std_msgs/msg/Bool', dict(qos, depth=1,
                                                                    durability='transient_local'))
        step = 10_000
        for k0 in range(0, n, step):
            k = np.arange(k0, min(k0 + step, n))
            f = synthetic_block(k, T, t_inj)
            cols = {r.topic: np.column_stack([f[x] for x in r.fields]) for r in topics.RECORDS}
            for j, kk in enumerate(k.tolist()):
                base = kk * period_ns
                bag.write(topics.CLOCK, cdr.encode_clock(base // 10**9, base % 10**9), base)
                for r in topics.RECORDS:
                    if r.batched:
                        if (kk + 1) % BATCH == 0 or kk == n - 1:
                            lo = j - (kk % BATCH)
                            bag.write(r.topic, cdr.encode_rows(r.fields, cols[r.topic][lo:j + 1],
                                                               batched=True), base + 2000)
                    else:
                        bag.write(r.topic, codecs[r.topic].encode(*cols[r.topic][j]),
                                  base + 1000)
                bag.write(topics.RESIDUAL, cdr.encode_float64(f['residual'][j]), base + 1500)
                fl = f['i_m'][j] > 0.5
                if fl != flag:
                    bag.write(topics.FAULT_FLAG, cdr.encode_bool(fl), base + 1500)
                    flag = fl
            while bag.pending() > 200_000:   # keep the writer queue (memory) bounded
                time.sleep(0.05)
    return n, time.perf_counter() - t0


def run_analyze(bag, out, extra):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, '-m', 'hydro_ftc.app.cli', 'analyze', str(bag),
                             '--out', str(out), *extra], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    output = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    return wall, usage.ru_maxrss / 1024.0, os.waitstatus_to_exitcode(status), output


def decode_bench(n=200_000):
    rec = topics.STATE_RECORD
    values = tuple(float(i) for i in range(len(rec.fields)))
    data = cdr.RawCodec(rec.fields).encode(*values)
    out = {}
    t0 = time.perf_counter()
    for _ in range(n):
        cdr.decode_float64_multi_array(data)
    out['hydro_ftc.bag.cdr.decode_float64_multi_array'] = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    for _ in range(n):
        cdr.decode_rows(data)
    out['hydro_ftc.bag.cdr.decode_rows (+layout check)'] = (time.perf_counter() - t0) / n
    batch = [data] * n
    t0 = time.perf_counter()
    cdr.decode_rows_bulk(batch, rec.fields)
    out['hydro_ftc.bag.cdr.decode_rows_bulk'] = (time.perf_counter() - t0) / n
    try:
        from rclpy.serialization import deserialize_message
        from std_msgs.msg import Float64MultiArray
        t0 = time.perf_counter()
        for _ in range(n // 4):
            deserialize_message(data, Float64MultiArray)
        out['rclpy deserialize_message'] = (time.perf_counter() - t0) / (n // 4)
    except ImportError:
        pass
    try:
        from mcap_ros2.decoder import DecoderFactory

        from hydro_ftc.bag.schema import message_definition
        from mcap.records import Schema
        schema = Schema(id=1, name='std_msgs/msg/Float64MultiArray', encoding='ros2msg',
                        data=message_definition('std_msgs/msg/Float64MultiArray').encode())
        dec = DecoderFactory().decoder_for('cdr', schema)
        t0 = time.perf_counter()
        for _ in range(n // 4):
            dec(data)
        out['mcap_ros2 (mcap-ros2-support) decoder'] = (time.perf_counter() - t0) / (n // 4)
    except ImportError:
        out['mcap_ros2 (mcap-ros2-support) decoder'] = None
    for name, s in out.items():
        print(f'{name:45s} ' + ('not installed' if s is None else f'{s * 1e6:8.2f} us/msg'))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--minutes', type=float, default=60.0)
    ap.add_argument('--dir', default='/tmp/bench_analysis')
    ap.add_argument('--keep', action='store_true', help='reuse an existing bag of that size')
    ap.add_argument('--decode-only', action='store_true')
    args = ap.parse_args(argv)
    if args.decode_only:
        decode_bench()
        return 0
    run_dir = Path(args.dir) / f'run_{args.minutes:g}min'
    if not (args.keep and (run_dir / 'bag' / 'metadata.yaml').exists()):
        shutil.rmtree(run_dir, ignore_errors=True)
        n, gen_s = generate(run_dir, args.minutes)
        print(f'generated {n} samples ({args.minutes:g} min) in {gen_s:.1f} s')
    size = sum(p.stat().st_size for p in (run_dir / 'bag').iterdir())
    print(f'bag: {run_dir / "bag"} ({size / 2**20:.0f} MiB)')
    for extra in (['--no-plots'], []):
        wall, rss, code, output = run_analyze(run_dir / 'bag', run_dir / 'analysis', extra)
        label = ' '.join(extra) or '(with figures)'
        print(f'analyze {label}: wall {wall:.1f} s, peak RSS {rss:.0f} MiB, exit {code}')
        if code:
            print(output)
    print('last output:\n' + output)
    return 0


if __name__ == '__main__':
    sys.exit(main())
