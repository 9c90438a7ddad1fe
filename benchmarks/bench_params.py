"""Cost of one live parameter change on the plant node (the ``ros2 param set`` path).

    .venv/bin/python benchmarks/bench_params.py [--sets 200]
    .venv/bin/python benchmarks/bench_params.py --graph [--root DIR] [--graph-sets 5]

``--graph``: a realtime fault-free run of ``hydro-ftc run`` (from the tree ``--root``, default
this one, so the same script measures another checkout) with an observer in this process;
every second from 2 s on, a parameter client sets ``fault.ct`` on /plant (what ``ros2 param
set`` does). Prints, per set, the sample at which the plant applied it (from
/hydro/plant_truth ct_true) and the periods the plant's 1 kHz timer skipped from 40 samples
before to 20 after it (the run summary's ``skips``), and the skips elsewhere in the run for
comparison. Run it under ``flock /tmp/hydro_heavy.lock``.

Builds a real :class:`hydro_ftc.ros.plant_node.PlantNode` in this process (own domain, nothing
else on it) and times ``node.set_parameters`` - the on-set validation, the post-set callback and
the plant's fault update, i.e. everything the parameter service runs in the node's executor
before the next 1 kHz tick can - for alternating ``fault.ct`` values. Prints the median, p99 and
maximum in ms and as 1 kHz ticks (1 ms each), and how many YAML files were parsed per set.

Measured on the 2-core VM: main 47d9135 median 8.05 ms (8 ticks; p99 16.4 ms), 1 YAML parse
per set (config/hydro_ftc.yaml re-read to rebuild the scenario); now no parse, the log line
written outside the set (an rclpy log call costs ~0.4 ms), median ~0.1 ms. ``--graph`` (5
sets, loaded machine): 47d9135 skipped 15-17 periods at each set (the set applied ~18
samples after the stall began); now 0 at every set.
"""
import argparse
import statistics
import sys
import time


def graph(root, n_sets):
    """The --graph measurement (see the module docstring)."""
    import json
    import subprocess
    import tempfile
    from pathlib import Path

    import numpy as np
    here = Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(here / 'test'))
    from graph_support import Probe, write_scenario
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from hydro_ftc.core import topics
    root = Path(root).resolve()
    tmp = Path(tempfile.mkdtemp(prefix='bench_params_'))
    duration = 2.0 + n_sets + 1.0
    scen = write_scenario(tmp / 's.yaml', 'fault_free.yaml', {'sim.duration_s': duration})
    probe = Probe()
    try:
        env = dict(probe.env, PYTHONPATH=str(root))
        cmd = [sys.executable, '-m', 'hydro_ftc.app.run', str(scen), '--out', str(tmp / 'run'),
               '--quiet', '--no-record', '--mode', 'realtime', '--observers', 'probe']
        proc = subprocess.Popen(cmd, env=env, cwd=root, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        client = AsyncParameterClient(probe.node, '/plant')
        if not client.wait_for_services(timeout_sec=120.0):
            raise RuntimeError('no /plant parameter service')
        for i in range(n_sets):
            target = int((2.0 + i) * 1000)
            while probe.latest_sample() < target and proc.poll() is None:
                time.sleep(0.002)
            future = client.set_parameters([Parameter('fault.ct', value=1e-8 * (i + 1))])
            while not future.done() and proc.poll() is None:
                time.sleep(0.002)
        _, err = proc.communicate(timeout=600)
        if proc.returncode != 0:
            raise RuntimeError(f'run failed ({proc.returncode}): {err}')
        probe.wait_done(int(duration * 1000) - 5)
        rows = sorted(probe.rows[topics.PLANT_TRUTH])  # realtime: skipped samples have none
        i_ct = topics.PLANT_TRUTH_RECORD.index('ct_true')
        ct = np.array([r[i_ct] for r in rows])
        applied = [int(rows[j][0]) for j in np.flatnonzero(np.diff(ct) != 0) + 1]
        summary = json.loads((tmp / 'run' / 'run.json').read_text())['plant_summary']
    finally:
        probe.close()
    skips = summary.get('skips', [])
    print(f'realtime run of {duration:g} s from {root} ({n_sets} live sets of fault.ct on '
          '/plant):')
    near_total = 0
    # a skip that stalls the set delays its application: look 40 samples back
    for k in applied:
        near = [s for s in skips if k - 40 <= s[0] <= k + 20]
        got = sum(s[1] for s in near)
        near_total += got
        print(f'    set applied at sample {k}: {got} periods skipped in [k-40, k+20] {near}')
    rest = [s for s in skips if not any(k - 40 <= s[0] <= k + 20 for k in applied)]
    print(f'    elsewhere in the run: {sum(s[1] for s in rest)} periods skipped {rest[:10]}; '
          f'ticks on time {summary["ticks_on_time_pct"]:.2f} %')
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--sets', type=int, default=200)
    ap.add_argument('--graph', action='store_true', help='measure in a realtime graph run')
    ap.add_argument('--graph-sets', type=int, default=5)
    ap.add_argument('--root', default=str(__import__('pathlib').Path(__file__).resolve()
                                          .parent.parent), help='--graph: the tree to run')
    args = ap.parse_args(argv)
    if args.graph:
        return graph(args.root, args.graph_sets)
    from hydro_ftc.graph_env import allocate_domain, confine_current_process
    lease = allocate_domain()
    import os
    os.environ['ROS_DOMAIN_ID'] = str(lease.domain_id)
    confine_current_process()
    import rclpy
    from rclpy.parameter import Parameter

    from hydro_ftc.core import params as core
    from hydro_ftc.core.params import defaults_file
    from hydro_ftc.ros.host import quiet_garbage_collector
    from hydro_ftc.core.node_params import load_node_values
    from hydro_ftc.ros.plant_node import NAME, PlantNode

    parsed = [0]
    real = core.load_yaml_file

    def counting(path):
        parsed[0] += 1
        return real(path)
    core.load_yaml_file = counting
    argv_node = ['plant', '--ros-args', '--params-file', str(defaults_file())]
    values = load_node_values(NAME, argv_node)
    rclpy.init(args=argv_node)
    node = PlantNode(values)
    quiet_garbage_collector()  # as run_node does once the node is built
    parsed[0] = 0
    times = []
    for i in range(args.sets):
        value = 1e-7 if i % 2 == 0 else 2e-7
        t0 = time.perf_counter()
        result = node.set_parameters([Parameter('fault.ct', value=value)])[0]
        times.append((time.perf_counter() - t0) * 1e3)
        assert result.successful, result.reason
    node.destroy_node()
    rclpy.try_shutdown()
    times.sort()
    med = statistics.median(times)
    p99 = times[int(0.99 * (len(times) - 1))]
    print(f'live set of fault.ct on /plant ({args.sets} sets, in-process set_parameters):')
    print(f'    median {med:.3f} ms, p99 {p99:.3f} ms, max {times[-1]:.3f} ms '
          f'= {med:.2f} / {p99:.2f} / {times[-1]:.2f} ticks of 1 ms')
    print(f'    YAML files parsed per set: {parsed[0] / args.sets:g}')
    lease.release()
    return 0


if __name__ == '__main__':
    sys.exit(main())
