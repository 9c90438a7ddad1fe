"""The rclpy floor of the lockstep loop: a 2-process ping-pong with nothing else in it.

    .venv/bin/python benchmarks/rclpy_pingpong.py [--round-trips 10000] [--cpus 0,0|off]

Two processes on a private domain, each one node spun by the project's executor
(:func:`hydro_ftc.ros.spin.spin`: EventsExecutor), the project's per-sample QoS (reliable,
volatile, keep-last; ``hydro_ftc.ros.qos``) and hot path (raw CDR bytes of the 1-row
Float64MultiArray layout, :class:`hydro_ftc.bag.cdr.RawCodec`): ``ping`` publishes sample k
(the 8 fields of /hydro/state), ``pong`` answers it (the 3 fields of /hydro/command), ``ping``
sends k+1 on the answer to k. That is the plant <-> controller round trip with no physics, no
detector and no bookkeeping: the fastest a 2-process rclpy lockstep can go on this machine.
Prints one JSON line ``{"round_trips": N, "wall_s": ..., "steps_per_s": ...}`` (wall time from
the first ping to the last answer). :func:`measure` runs it from another script
(benchmarks/bench_graph.py). Each side gives up with exit code 1 and a message when the other
never appears (``STARTUP_DEADLINE_S``) or stops answering (``SILENCE_DEADLINE_S``), instead of
spinning for ever.
"""
import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PING, PONG = '/bench/ping', '/bench/pong'
STARTUP_DEADLINE_S = 60.0
"""Longest wait for the other side to be discovered (s)."""
SILENCE_DEADLINE_S = 10.0
"""Longest wait for the next message once the round trips have started (s)."""


def _node(role, n, startup_deadline_s=STARTUP_DEADLINE_S):
    import rclpy
    from rclpy.node import Node
    from rclpy.task import Future
    from std_msgs.msg import Float64MultiArray

    from hydro_ftc.core import topics
    from hydro_ftc.ros import qos
    from hydro_ftc.ros.messages import RawCodec
    from hydro_ftc.ros.spin import spin

    rclpy.init()
    node = Node(f'pingpong_{role}')
    state, command = RawCodec(topics.STATE_FIELDS), RawCodec(topics.COMMAND_FIELDS)
    done = Future()
    out = {}
    last = [time.monotonic(), False]  # time of the latest message, started yet

    def alive():
        last[0], last[1] = time.monotonic(), True

    def watch():
        quiet = time.monotonic() - last[0]
        limit = SILENCE_DEADLINE_S if last[1] else startup_deadline_s
        if quiet > limit and not done.done():
            out['error'] = (f'{role}: no message from the other side for {quiet:.1f} s '
                            f'(limit {limit:.0f} s, {"after" if last[1] else "before"} the start)')
            done.set_result(False)
    node.create_timer(1.0, watch)
    if role == 'pong':
        pub = node.create_publisher(Float64MultiArray, PONG, qos.SAMPLE_PUB)

        def on_ping(data):
            alive()
            k = state.decode(data)[0]
            pub.publish(command.encode(k, k * 1e-3, 0.0))
            if k < 0:
                done.set_result(True)
        node.create_subscription(Float64MultiArray, PING, on_ping, qos.SAMPLE_SUB, raw=True)
    else:
        pub = node.create_publisher(Float64MultiArray, PING, qos.SAMPLE_PUB)
        row = [0.0] * (len(topics.STATE_FIELDS) - 2)
        t0 = [0.0]

        def send(k):
            pub.publish(state.encode(float(k), k * 1e-3, *row))

        def on_pong(data):
            alive()
            k = int(command.decode(data)[0])
            if k < 0:
                done.set_result(True)
            elif k + 1 < n:
                send(k + 1)
            else:
                out['wall_s'] = time.perf_counter() - t0[0]
                send(-1)
        node.create_subscription(Float64MultiArray, PONG, on_pong, qos.SAMPLE_SUB, raw=True)

        def start():
            if pub.get_subscription_count() and node.count_publishers(PONG):
                timer.cancel()
                time.sleep(0.5)  # let both sides' reliable endpoints finish matching
                t0[0] = time.perf_counter()
                alive()
                send(0)
        timer = node.create_timer(0.05, start)
    spin(node, stop_future=done)
    node.destroy_node()
    rclpy.try_shutdown()
    if 'error' in out:
        print(out['error'], file=sys.stderr)
        raise SystemExit(1)
    if role == 'ping':
        print(json.dumps({'round_trips': n, 'wall_s': out['wall_s'],
                          'steps_per_s': n / out['wall_s']}))


def measure(round_trips=10000, cpus=(None, None), env=None, timeout=300):
    """Run ping and pong as two processes (pinned to ``cpus``: a CPU id or None each) on a
    private domain; the ping's result dict."""
    from hydro_ftc.graph_env import allocate_domain, graph_environment
    lease = allocate_domain()
    try:
        env = graph_environment(base=env, lease=lease)
        procs = []
        for role, cpu in zip(('pong', 'ping'), cpus):
            cmd = [sys.executable, str(Path(__file__).resolve()), '--role', role,
                   '--round-trips', str(round_trips)]
            if cpu is not None:
                cmd = ['taskset', '-c', str(cpu)] + cmd
            procs.append(subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, text=True))
        out, err = procs[1].communicate(timeout=timeout)
        procs[0].communicate(timeout=30)
        if procs[1].returncode != 0:
            raise RuntimeError(f'ping failed ({procs[1].returncode}): {err}')
        return json.loads(out.strip().splitlines()[-1])
    finally:
        for p in locals().get('procs', []):
            if p.poll() is None:
                p.kill()
        lease.release()


def measure_retry(round_trips=10000, cpus=(None, None), env=None):
    """:func:`measure`, once more after a failed one (said on stderr): a ping that gave up
    (its other side never came or went silent) ended a whole bench_graph window before it
    printed its figures, after every lockstep run had been made."""
    try:
        return measure(round_trips, cpus=cpus, env=env)
    except (RuntimeError, subprocess.TimeoutExpired) as exc:
        print(f'rclpy ping-pong: {exc}; once more', file=sys.stderr, flush=True)
        return measure(round_trips, cpus=cpus, env=env)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--role', choices=('ping', 'pong'))
    ap.add_argument('--round-trips', type=int, default=10000)
    ap.add_argument('--startup-deadline-s', type=float, default=STARTUP_DEADLINE_S,
                    help='give up when the other side is not seen within this time (s)')
    ap.add_argument('--cpus', default='off',
                    help='"off" (no pinning) or PING_CPU,PONG_CPU, e.g. 0,0 or 0,1')
    args = ap.parse_args(argv)
    if args.role:
        sys.path.insert(0, str(ROOT))
        _node(args.role, args.round_trips, args.startup_deadline_s)
        return 0
    cpus = (None, None) if args.cpus == 'off' else tuple(int(c) for c in args.cpus.split(','))
    print(json.dumps(measure(args.round_trips, cpus=(cpus[1], cpus[0]), env=os.environ)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
