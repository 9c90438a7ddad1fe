"""Cost of one live parameter change on the plant node (the ``ros2 param set`` path).

    .venv/bin/python benchmarks/bench_params.py [--sets 200]

Builds a real :class:`hydro_ftc.ros.plant_node.PlantNode` in this process (own domain, nothing
else on it) and times ``node.set_parameters`` - the on-set validation, the post-set callback and
the plant's fault update, i.e. everything the parameter service runs in the node's executor
before the next 1 kHz tick can - for alternating ``fault.ct`` values. Prints the median, p99 and
maximum in ms and as 1 kHz ticks (1 ms each), and how many YAML files were parsed per set.

Measured on the 2-core VM: main 47d9135 median 8.05 ms (8 ticks; p99 16.4 ms), 1 YAML parse
per set (config/hydro_ftc.yaml re-read to rebuild the scenario); now no parse, the log line
written outside the set (an rclpy log call costs ~0.4 ms), median ~0.1 ms.
"""
import argparse
import statistics
import sys
import time


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--sets', type=int, default=200)
    args = ap.parse_args(argv)
    from hydro_ftc.graph_env import allocate_domain, confine_current_process
    lease = allocate_domain()
    import os
    os.environ['ROS_DOMAIN_ID'] = str(lease.domain_id)
    confine_current_process()
    import rclpy
    from rclpy.parameter import Parameter

    from hydro_ftc.core import params as core
    from hydro_ftc.core.params import defaults_file
    from hydro_ftc.ros.graph import quiet_garbage_collector
    from hydro_ftc.ros.params import load_node_values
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
