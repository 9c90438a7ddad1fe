"""Benchmark the ``recorder`` node: 4 topics at 1 kHz for ~10 s, published vs. recorded.

Run from the repository root: ``.venv/bin/python benchmarks/bench_recorder.py [--duration-s 10]
[--compression zstd]``. Starts the recorder as a subprocess on a private ROS_DOMAIN_ID
(localhost only), publishes /hydro/state, /hydro/command, /hydro/detector_status
(Float64MultiArray) and /hydro/fault_flag (Bool, transient local) every 1 ms, stops the
recorder with SIGINT once it reports everything received (or after a grace time), and prints
per topic the counts published and recorded, the longest recorder callback ("callback
stall", measured inside the recorder), the longest chunk write on its writer thread, and the
largest gap between consecutive receive times in the bag, the bag size and the recorder's
CPU time (user + sys, from wait4). ``--compression`` defaults to the recorder's default (zstd).
"""
import argparse
import os
import random
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / 'test')]

from hydro_ftc.graph_env import apply_to_current_process  # noqa: E402

apply_to_current_process()

import rclpy  # noqa: E402
from bag_helpers import quiet_domain, start_recorder, state_msg, wait_for  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile  # noqa: E402
from rclpy.task import Future  # noqa: E402
from std_msgs.msg import Bool, Float64MultiArray  # noqa: E402

from hydro_ftc.core import topics  # noqa: E402
from hydro_ftc.bag.reader import read_messages  # noqa: E402
from hydro_ftc.ros.spin import spin  # noqa: E402

ARRAY_TOPICS = (topics.STATE, topics.COMMAND, topics.DETECTOR_STATUS)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--duration-s', type=float, default=10.0)
    parser.add_argument('--rate-hz', type=float, default=1000.0)
    parser.add_argument('--compression', default='zstd', choices=['none', 'zstd', 'lz4'])
    parser.add_argument('--out', default=None, help='bag directory (default: a temp dir)')
    args = parser.parse_args(argv)

    workdir = Path(tempfile.mkdtemp(prefix='bench_recorder_'))
    bag = Path(args.out) if args.out else workdir / 'bag'
    current = int(os.environ['ROS_DOMAIN_ID'])  # keep it unless other nodes run there
    os.environ['ROS_DOMAIN_ID'] = str(quiet_domain([current] + random.sample(range(1, 102), 8)))
    rclpy.init()
    node = rclpy.create_node('bench_publisher')
    pubs = {name: node.create_publisher(Float64MultiArray, name, 100) for name in ARRAY_TOPICS}
    pubs[topics.FAULT_FLAG] = node.create_publisher(
        Bool, topics.FAULT_FLAG,
        QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    status = {}

    def on_status(msg):
        for entry in msg.status:
            if entry.name.startswith('recorder'):
                status.update({kv.key: kv.value for kv in entry.values})
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_status, 10)
    stop = Future()
    spinner = threading.Thread(target=spin, args=(node,),
                               kwargs={'stop_future': stop, 'chunk_s': 0.1}, daemon=True)
    spinner.start()

    proc = start_recorder(bag, workdir, f'compression:={args.compression}',
                          f'topics:=[{",".join(pubs)}]')
    try:
        if not wait_for(lambda: all(p.get_subscription_count() for p in pubs.values()), 60):
            print('recorder did not subscribe; log:', workdir / 'recorder.log')
            return 1
        n = int(round(args.duration_s * args.rate_hz))
        period = 1.0 / args.rate_hz
        published = dict.fromkeys(pubs, 0)
        late = 0
        max_pub_gap = 0.0
        last_pub = None
        msgs = [state_msg(k) for k in range(min(n, 1000))]
        t_start = next_t = time.monotonic()
        for k in range(n):
            now = time.monotonic()
            if last_pub is not None:
                max_pub_gap = max(max_pub_gap, now - last_pub)
            last_pub = now
            for name in ARRAY_TOPICS:
                pubs[name].publish(msgs[k % len(msgs)])
                published[name] += 1
            pubs[topics.FAULT_FLAG].publish(Bool(data=k % 2 == 0))
            published[topics.FAULT_FLAG] += 1
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -period:
                late += 1
        elapsed = time.monotonic() - t_start
        wait_for(lambda: all(status.get(t) == str(c) for t, c in published.items()), 30)
        final = dict(status)
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        _, status, usage = os.wait4(proc.pid, 0)  # CPU of the recorder process (user + sys)
        rc = os.waitstatus_to_exitcode(status)
        proc.returncode = rc
        cpu_s = usage.ru_utime + usage.ru_stime
        stop.set_result(True)
        spinner.join(5)
        node.destroy_node()
        rclpy.try_shutdown()

    recorded, last, max_gap = {}, {}, {}
    for item in read_messages(bag):
        recorded[item.topic] = recorded.get(item.topic, 0) + 1
        if item.topic in last:
            max_gap[item.topic] = max(max_gap.get(item.topic, 0),
                                      item.log_time_ns - last[item.topic])
        last[item.topic] = item.log_time_ns

    print(f'recorder exit code {rc}; bag {bag} ({args.compression}); published {n} ticks in '
          f'{elapsed:.3f} s ({n / elapsed:.1f} Hz), {late} ticks more than one period late, '
          f'max gap between publish ticks {max_pub_gap * 1e3:.3f} ms')
    print(f'{"topic":28s} {"published":>9s} {"recorded":>9s} {"dropped":>8s} '
          f'{"max recv gap ms":>16s}')
    for name, count in published.items():
        got = recorded.get(name, 0)
        print(f'{name:28s} {count:9d} {got:9d} {count - got:8d} '
              f'{max_gap.get(name, 0) / 1e6:16.3f}')
    size = sum(f.stat().st_size for f in bag.glob('*.mcap'))
    print(f'bag size {size / 1e6:.3f} MB ({size / max(n, 1):.1f} B per tick of '
          f'{len(published)} messages); recorder CPU {cpu_s:.2f} s '
          f'({100 * cpu_s / elapsed:.1f} % of a core over the {elapsed:.1f} s of publishing; '
          f'includes start-up and close)')
    callback_ms = float(final.get('max_callback_s', 'nan')) * 1e3
    chunk_ms = float(final.get('max_chunk_write_s', 'nan')) * 1e3
    print(f'max recorder callback (stall) {callback_ms:.3f} ms; '
          f'max chunk write on writer thread {chunk_ms:.3f} ms; '
          f'chunks {final.get("chunks")}, queue at end {final.get("queue")}')
    return 0 if rc == 0 and all(recorded.get(t, 0) == c for t, c in published.items()) else 2


if __name__ == '__main__':
    sys.exit(main())
