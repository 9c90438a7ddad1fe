"""The topology floor of the lockstep graph: its processes and messages, none of its work.

    .venv/bin/python benchmarks/topology_floor.py [--pattern today|logs|logs_all|norec|all]
                                                  [--samples 10000] [--runs 3] [--batch 10]
                                                  [--no-floor]

Four processes on a private domain (plant, controller, detector and - except ``norec`` - a
recorder), each one node spun by the project's executor (:func:`hydro_ftc.ros.spin.spin`:
EventsExecutor), exchanging per sample exactly the messages of ``hydro-ftc run --mode
lockstep`` (docs/architecture.md, "Lockstep protocol"): the same topics, QoS
(:mod:`hydro_ftc.ros.qos`, the recorder's requests as :func:`recorder_node.subscription_qos`
makes them), raw CDR bytes (:class:`hydro_ftc.bag.cdr.RawCodec`, the batched layout of
:func:`hydro_ftc.bag.cdr.encode_rows`) with the run token in every per-sample message, the
same order of publication - but no physics, no detector, no validation, no bag:

* plant: on command k: state k+1 (9 fields), then every ``batch`` samples ``/clock`` (best
  effort) and the ``/hydro/plant_truth`` batch (23 fields);
* detector: on state k: ``/hydro/detector_status`` k, then ``/hydro/residual``
  (std_msgs/Float64); ``/hydro/fault_flag`` (latched) once;
* controller: sample k once it has state k **and** the detector status of k-1 (none for
  k = 0), as the real controller does (``engine.LockstepInputs``): ``/hydro/command`` k, every
  ``batch`` samples the ``/hydro/controller_status`` batch (10 fields);
* recorder: subscribes raw and only counts what arrives.

Patterns (what the recorder subscribes; the nodes publish the same in all of them, so the
messages without a reader still cost their publish):

* ``today``: the per-sample state, command, detector status and residual, plus /clock,
  plant_truth, controller_status, fault_flag (main as of issue 15: 4 per sample + 3 per batch);
* ``logs``: the per-sample records from batched copies (``/hydro/log/state``, ``.../command``,
  ``.../detector_status``, published by plant, controller, detector every ``batch`` samples;
  branch speed-logs), the residual still per sample (1 per sample + 6 per batch);
* ``logs_all``: as ``logs`` without the residual (it is the ``residual`` field of
  detector_status: 0 per sample + 6 per batch);
* ``norec``: no recorder (the loop's 4 deliveries per sample only).

steps/s = samples / wall time from the first state to the last command, measured by the plant.
Prints one JSON line per run; with ``--runs`` > 1 the median and the spread per pattern, and
(unless ``--no-floor``) the 2-process ping-pong floor (benchmarks/rclpy_pingpong.py) measured in
the same window and each pattern's ratio to it. :func:`measure` runs it from another script
(benchmarks/bench_graph.py).
"""
import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
READY, DONE = '/bench/ready', '/bench/done'
PATTERNS = ('today', 'logs', 'logs_all', 'norec')
START_TIMEOUT_S = 30.0
TOKEN = 0x5EED1234
"""The run token every per-sample message carries (any 32-bit value; the real graph's comes
from the plant's run_id, :func:`hydro_ftc.core.traffic.run_token`)."""


def recorder_topics(pattern):
    """The topics the recorder subscribes in ``pattern`` (empty: no recorder)."""
    from hydro_ftc.core import topics as t
    if pattern == 'norec':
        return []
    common = [t.CLOCK, t.PLANT_TRUTH, t.CONTROLLER_STATUS, t.FAULT_FLAG]
    if pattern == 'today':
        return [t.STATE, t.COMMAND, t.DETECTOR_STATUS, t.RESIDUAL] + common
    logs = [t.LOG_TOPIC_OF[r] for r in (t.STATE, t.COMMAND, t.DETECTOR_STATUS)]
    return logs + ([t.RESIDUAL] if pattern == 'logs' else []) + common


class _Batch:
    """Rows collected into the batched layout's CDR bytes (token in data_offset)."""

    def __init__(self, pub, fields, batch):
        from hydro_ftc.bag.cdr import encode_rows
        self.pub, self.fields, self.batch, self.rows = pub, fields, batch, []
        self.encode = encode_rows

    def add(self, row):
        self.rows.append(row)
        if len(self.rows) == self.batch:
            self.flush()

    def flush(self):
        if self.rows:
            self.pub.publish(self.encode(self.fields, self.rows, batched=True, token=TOKEN))
            self.rows = []


def _role(role, pattern, n, batch):
    import rclpy
    from rclpy.duration import Duration
    from rclpy.node import Node
    from rclpy.task import Future
    from rosgraph_msgs.msg import Clock as ClockMsg
    from std_msgs.msg import Bool, Float64, Float64MultiArray, String

    from hydro_ftc.bag.cdr import RawCodec, encode_clock, encode_float64
    from hydro_ftc.core import topics as t
    from hydro_ftc.ros import qos
    from hydro_ftc.ros.host import quiet_garbage_collector
    from hydro_ftc.ros.spin import spin

    rclpy.init()
    node = Node(role)
    rec = recorder_topics(pattern)
    logs = pattern in ('logs', 'logs_all')
    done = Future()
    T = 1e-3
    pubs = {}  # topic -> (publisher, expected matched readers)

    def pub(topic, msg_type, profile, readers):
        p = node.create_publisher(msg_type, topic, profile)
        pubs[topic] = (p, readers + (1 if topic in rec else 0))
        return p

    def batch_of(record, topic=None):
        """Rows of ``record`` batched on ``topic`` (default: the record's own topic)."""
        return _Batch(pub(topic or record.topic, Float64MultiArray, qos.SAMPLE_PUB, 0),
                      record.fields, batch)

    subs = []

    def sub(topic, msg_type, cb, profile=qos.SAMPLE_SUB):
        subs.append(topic)
        node.create_subscription(msg_type, topic, cb, profile, raw=True)

    state = RawCodec(t.STATE_FIELDS, TOKEN)
    command = RawCodec(t.COMMAND_FIELDS, TOKEN)
    status = RawCodec(t.DETECTOR_STATUS_FIELDS, TOKEN)
    out = {}
    if role == 'plant':
        p_clock = pub(t.CLOCK, ClockMsg, qos.CLOCK, 0)
        log = batch_of(t.STATE_RECORD, t.LOG_TOPIC_OF[t.STATE]) if logs else None
        p_state = pub(t.STATE, Float64MultiArray, qos.SAMPLE_PUB, 2)
        truth = batch_of(t.PLANT_TRUTH_RECORD)
        zeros_state = (0.0,) * (len(t.STATE_FIELDS) - 3)
        zeros_truth = (0.0,) * (len(t.PLANT_TRUTH_FIELDS) - 2)
        t0 = [0.0]

        def send(k):
            row = (float(k), k * T) + zeros_state + (k - 1.0,)
            p_state.publish(state.encode(*row))
            if log is not None:
                log.add(row)
            if k % batch == 0:
                sec, nsec = divmod(round(k * T * 1e9), 1_000_000_000)
                p_clock.publish(encode_clock(sec, nsec))
            truth.add((float(k), k * T) + zeros_truth)

        last = [0, time.monotonic()]  # the last command's sample, when it came

        def on_command(data):
            k = int(command.decode(data)[0])
            last[:] = k, time.monotonic()
            if k + 1 < n:
                send(k + 1)
                return
            out['wall_s'] = time.perf_counter() - t0[0]
            truth.flush()
            if log is not None:
                log.flush()
            p_done.publish(String(data='done'))
            done.set_result(True)
        sub(t.COMMAND, Float64MultiArray, on_command)
        ready = set()
        sub_ready = node.create_subscription(
            String, READY, lambda m: ready.add(m.data), qos.LATCHED)
        p_done = node.create_publisher(String, DONE, qos.LATCHED)
        others = {'controller', 'detector'} | ({'recorder'} if rec else set())

        deadline = time.monotonic() + START_TIMEOUT_S

        def start():
            if time.monotonic() > deadline:  # a start-up that never completes: say why
                out['error'] = (f'not started in {START_TIMEOUT_S:g} s: ready {sorted(ready)}, '
                                'matched readers ' + ', '.join(
                                    f'{topic} {p.get_subscription_count()}/{k}'
                                    for topic, (p, k) in pubs.items()))
                timer.cancel()
                done.set_result(False)
            if others <= ready and all(p.get_subscription_count() >= k
                                       for p, k in pubs.values()):
                timer.cancel()
                time.sleep(0.5)  # let the reliable endpoints finish matching
                t0[0] = time.perf_counter()
                last[1] = time.monotonic()
                send(0)
                node.create_timer(1.0, stalled)
        timer = node.create_timer(0.05, start)

        def stalled():
            if not done.done() and time.monotonic() - last[1] > START_TIMEOUT_S / 3:
                out['error'] = f'stalled after the command of sample {last[0]}'
                done.set_result(False)
        node.keep = sub_ready
    else:
        p_ready = node.create_publisher(String, READY, qos.LATCHED)
        node.create_subscription(String, DONE, lambda m: done.set_result(True)
                                 if not done.done() else None, qos.LATCHED)
    if role == 'detector':
        log = (batch_of(t.DETECTOR_STATUS_RECORD, t.LOG_TOPIC_OF[t.DETECTOR_STATUS]) if logs
               else None)
        p_det = pub(t.DETECTOR_STATUS, Float64MultiArray, qos.SAMPLE_PUB, 1)
        p_res = pub(t.RESIDUAL, Float64, qos.SAMPLE_PUB, 0)
        p_flag = pub(t.FAULT_FLAG, Bool, qos.LATCHED, 0)
        zeros = (0.0,) * (len(t.DETECTOR_STATUS_FIELDS) - 2)
        first = [True]

        def on_state(data):
            v = state.decode(data)
            row = (v[0], v[1]) + zeros
            p_det.publish(status.encode(*row))
            p_res.publish(encode_float64(0.0))
            if first[0]:
                p_flag.publish(Bool(data=False))
                first[0] = False
            if log is not None:
                log.add(row)
                if v[0] == n - 1:
                    log.flush()
        sub(t.STATE, Float64MultiArray, on_state)
    elif role == 'controller':
        log = batch_of(t.COMMAND_RECORD, t.LOG_TOPIC_OF[t.COMMAND]) if logs else None
        p_cmd = pub(t.COMMAND, Float64MultiArray, qos.SAMPLE_PUB, 1)
        ctl = batch_of(t.CONTROLLER_STATUS_RECORD)
        zeros = (0.0,) * (len(t.CONTROLLER_STATUS_FIELDS) - 2)
        states, flags, nxt = {}, {}, [0]

        def drain():
            k = nxt[0]
            while k in states and (k == 0 or k - 1 in flags):
                v = states.pop(k)
                flags.pop(k - 1, None)
                row = (v[0], v[1], 0.0)
                p_cmd.publish(command.encode(*row))
                if log is not None:
                    log.add(row)
                ctl.add((v[0], v[1]) + zeros)
                k += 1
                if k == n:
                    ctl.flush()
                    if log is not None:
                        log.flush()
            nxt[0] = k

        def on_state(data):
            v = state.decode(data)
            states[int(v[0])] = v
            drain()

        def on_status(data):
            v = status.decode(data)
            flags[int(v[0])] = v[4] > 0.5
            drain()
        sub(t.DETECTOR_STATUS, Float64MultiArray, on_status)
        sub(t.STATE, Float64MultiArray, on_state)
    elif role == 'recorder':
        counts = {topic: 0 for topic in rec}

        def counter(topic):
            def on_message(data):
                counts[topic] += 1
            return on_message
        for topic in rec:
            msg_type = {t.CLOCK: ClockMsg, t.RESIDUAL: Float64, t.FAULT_FLAG: Bool}.get(
                topic, Float64MultiArray)
            profile = {t.CLOCK: qos.CLOCK, t.FAULT_FLAG: qos.LATCHED}.get(topic,
                                                                          qos.OBSERVER_SUB)
            sub(topic, msg_type, counter(topic), profile)
        out['counts'] = counts
    if role != 'plant':
        def ready_check():
            if all(p.get_subscription_count() >= k for p, k in pubs.values()) and all(
                    node.count_publishers(topic) for topic in subs):
                timer.cancel()
                p_ready.publish(String(data=role))
        timer = node.create_timer(0.05, ready_check)
    quiet_garbage_collector()
    spin(node, stop_future=done)
    if role == 'plant' and 'error' in out:
        print(out['error'], file=sys.stderr, flush=True)
        p_done.publish(String(data='aborted'))
        time.sleep(0.5)
        raise SystemExit(2)
    if role == 'plant':
        for p, _ in pubs.values():
            p.wait_for_all_acked(Duration(seconds=2.0))
        print(json.dumps({'pattern': pattern, 'samples': n, 'wall_s': out['wall_s'],
                          'steps_per_s': n / out['wall_s']}), flush=True)
    elif role == 'recorder':  # the last batches may come after the plant's done
        tail = Future()
        node.create_timer(0.5, lambda: tail.set_result(True) if not tail.done() else None)
        spin(node, stop_future=tail)
        print(json.dumps({'counts': counts}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def measure(pattern, samples=10000, batch=10, env=None, timeout=120):
    """Run one skeleton graph of ``pattern`` on a private domain; the plant's result dict
    (``steps_per_s``, ``wall_s``; ``recorder_counts``: messages the recorder got per topic)."""
    from hydro_ftc.graph_env import allocate_domain, graph_environment
    lease = allocate_domain()
    procs = {}
    try:
        env = graph_environment(base=env, lease=lease)
        roles = ['controller', 'detector'] + (['recorder'] if pattern != 'norec' else [])
        for role in roles + ['plant']:
            cmd = [sys.executable, str(Path(__file__).resolve()), '--role', role,
                   '--pattern', pattern, '--samples', str(samples), '--batch', str(batch)]
            procs[role] = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                                           stderr=subprocess.PIPE, text=True)
        out, err = procs['plant'].communicate(timeout=timeout)
        if procs['plant'].returncode != 0:
            raise RuntimeError(f'{pattern}: plant failed ({procs["plant"].returncode}): {err}')
        result = json.loads(out.strip().splitlines()[-1])
        for role in roles:
            o, e = procs[role].communicate(timeout=30)
            if procs[role].returncode != 0:
                raise RuntimeError(f'{role} failed ({procs[role].returncode}): {e}')
            if role == 'recorder':
                result['recorder_counts'] = json.loads(o.strip().splitlines()[-1])['counts']
        return result
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
        lease.release()


def measure_retry(pattern, samples=10000, batch=10, env=None):
    """steps/s of :func:`measure`; one retry after a failed start-up (said on stderr)."""
    try:
        return measure(pattern, samples, batch, env=env)['steps_per_s']
    except (RuntimeError, subprocess.TimeoutExpired) as exc:
        print(f'topology floor {pattern}: {exc}; once more', file=sys.stderr, flush=True)
        return measure(pattern, samples, batch, env=env)['steps_per_s']


def median(values):
    values = sorted(values)
    return values[len(values) // 2] if values else None


def measure_patterns(patterns, samples=10000, runs=3, batch=10, floor=True, env=None):
    """Each pattern ``runs`` times, interleaved (run i of every pattern, then i+1), and the
    ping-pong floor before and after; ``{'floor': [...], pattern: [steps/s, ...]}``."""
    sys.path.insert(0, str(ROOT / 'benchmarks'))
    import rclpy_pingpong
    got = {p: [] for p in patterns}
    got['floor'] = []
    for _ in range(runs):
        if floor:
            got['floor'].append(rclpy_pingpong.measure_retry(samples, env=env)['steps_per_s'])
        for p in patterns:
            got[p].append(measure_retry(p, samples, batch, env=env))
    if floor:
        got['floor'].append(rclpy_pingpong.measure(samples, env=env)['steps_per_s'])
    return got


def report(got):
    """Lines: median, spread and ratio to the floor's median per pattern."""
    floor = median(got.get('floor') or [])
    lines = []
    if floor:
        lines.append(f'rclpy ping-pong floor (unpinned): median {floor:.0f} steps/s (runs: '
                     + ', '.join(f'{v:.0f}' for v in got['floor']) + ')')
    for p, values in got.items():
        if p == 'floor' or not values:
            continue
        med = median(values)
        ratio = f' = {100 * med / floor:.0f} % of the floor' if floor else ''
        lines.append(f'topology floor {p:<9} median {med:.0f} steps/s{ratio} (runs: '
                     + ', '.join(f'{v:.0f}' for v in values)
                     + f'; spread {min(values):.0f}-{max(values):.0f})')
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--role', choices=('plant', 'controller', 'detector', 'recorder'))
    ap.add_argument('--pattern', default='all', choices=PATTERNS + ('all',))
    ap.add_argument('--samples', type=int, default=10000)
    ap.add_argument('--batch', type=int, default=10)
    ap.add_argument('--runs', type=int, default=3)
    ap.add_argument('--no-floor', action='store_true')
    args = ap.parse_args(argv)
    if args.role:
        sys.path.insert(0, str(ROOT))
        _role(args.role, args.pattern, args.samples, args.batch)
        return 0
    patterns = PATTERNS if args.pattern == 'all' else (args.pattern,)
    got = measure_patterns(patterns, args.samples, args.runs, args.batch,
                           floor=not args.no_floor, env=os.environ)
    print('\n'.join(report(got)))
    print(json.dumps(got))
    return 0


if __name__ == '__main__':
    sys.exit(main())
