"""What an oversize sample costs the DDS delivery, and whether a Fast DDS reader limit helps.

    .venv/bin/python benchmarks/bench_oversize_delivery.py [--mb 8] [--prealloc]

One process, a publisher and a raw subscriber of ``/hydro/state`` (reliable, depth 100, the
project's DDS profile, a free domain): 5 small samples, then two ``--mb`` MB arrays followed
at once by 5 small samples. Prints the sizes received in order and how long after publishing
the big ones and the first small one after them arrived. ``--prealloc``: the project's
profile plus a ``data_reader`` profile named ``/hydro/state`` with ``historyMemoryPolicy``
``PREALLOCATED`` and ``RMW_FASTRTPS_USE_QOS_FROM_XML=1`` - the only reader-side bound on a
sample's bytes in Fast DDS 2.14 (measured: the pool is sized for the unbounded type at 23
bytes, so every sample is dropped, the graph's own included; docs/security.md). A benchmark:
nothing is asserted.
"""
import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PROFILE = ROOT / 'hydro_ftc' / 'dds' / 'loopback.xml'


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--mb', type=float, default=8.0)
    ap.add_argument('--prealloc', action='store_true')
    args = ap.parse_args(argv)
    from hydro_ftc.graph_env import allocate_domain, apply_to_current_process
    lease = allocate_domain()
    apply_to_current_process(lease.domain_id)
    if args.prealloc:
        xml = Path(tempfile.mkdtemp(prefix='hydro_dds_')) / 'prealloc.xml'
        xml.write_text(PROFILE.read_text().replace('</profiles>', (
            '  <data_reader profile_name="/hydro/state">\n'
            '    <historyMemoryPolicy>PREALLOCATED</historyMemoryPolicy>\n'
            '  </data_reader>\n</profiles>')))
        os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(xml)
        os.environ['HYDRO_FTC_DDS_PROFILE'] = str(xml)
        os.environ['RMW_FASTRTPS_USE_QOS_FROM_XML'] = '1'
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64MultiArray

    from hydro_ftc.ros import qos
    rclpy.init(domain_id=lease.domain_id)
    sub, pub = rclpy.create_node('oversize_sub'), rclpy.create_node('oversize_pub')
    got = []
    sub.create_subscription(Float64MultiArray, '/hydro/state',
                            lambda d: got.append((time.monotonic(), len(d))), qos.SAMPLE_SUB,
                            raw=True)
    p = pub.create_publisher(Float64MultiArray, '/hydro/state', qos.SAMPLE_PUB)
    ex = SingleThreadedExecutor()
    ex.add_node(sub)
    ex.add_node(pub)
    threading.Thread(target=ex.spin, daemon=True).start()
    while p.get_subscription_count() < 1:
        time.sleep(0.01)
    time.sleep(0.5)
    small = Float64MultiArray(data=[1.0] * 9)
    big = Float64MultiArray(data=[3.14] * int(args.mb * (1 << 17)))
    for _ in range(5):
        p.publish(small)
    time.sleep(0.3)
    t0 = time.monotonic()
    p.publish(big)
    p.publish(big)
    for _ in range(5):
        p.publish(small)
    time.sleep(3.0)
    sizes = [n for _, n in got]
    after = [(round((t - t0) * 1e3, 1), n) for t, n in got if t >= t0]
    print(f'{"prealloc" if args.prealloc else "default"}: received sizes {sizes}')
    print('after the big ones were published (ms, bytes):', after)
    sys.stdout.flush()
    lease.release()
    os._exit(0)  # the executor thread is still in spin(); nothing to clean up in a benchmark


if __name__ == '__main__':
    sys.exit(main())
