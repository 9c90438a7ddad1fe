"""How long a reliable sample lost on UDP loopback takes to be repaired, and whether the end of
a writer's stream survives the writer's exit (the graph tests' "tail loss").

    .venv/bin/python benchmarks/bench_reliable_repair.py [--samples 6000] [--rate-hz 1000]
        [--burst 50] [--reader-rcvbuf 16384] [--profile FILE] [--ack-wait-s 2] [--runs 3]

Two processes on a private domain with the project's DDS environment
(``hydro_ftc.graph_env.graph_environment``): a *writer* publishes ``--samples`` 8-double
states (``qos.SAMPLE_PUB``, raw CDR) at ``--rate-hz`` in bursts of ``--burst``, then does what
every node does at the end of a run - ``wait_for_all_acked`` for at most 2 s
(``--ack-wait-s``) - and exits; a
*reader* (``qos.OBSERVER_SUB``) records each sample's publication sequence number and its
delivery delay (received minus source timestamp, the rmw message info) until 4 s after the
writer left. Losses are provoked on purpose: the reader's UDP receive buffer is
``--reader-rcvbuf`` bytes (``receiveBufferSize`` of the profile's UDPv4 transport, reader only),
so a burst overflows it (``RcvbufErrors`` of /proc/net/snmp, machine-wide, is printed).

A lost reliable sample holds back every later one of that writer (in-order delivery) until the
reader's ACKNACK, which Fast DDS sends only in answer to a writer HEARTBEAT: the delivery delay
of a repaired sample is the repair latency, bounded by the writer's heartbeat period (Fast DDS
default 3 s; ``<data_writer><times><heartbeatPeriod>`` of the profile). A sample lost shortly
before the writer exits, not repaired within its 2 s ack wait, never comes, and neither does
anything after it: ``missing_tail``.

Prints one JSON line per run: ``received`` of ``samples``, ``missing_tail`` (samples after the
last one received), ``max_delay_ms`` / ``p99_delay_ms``, ``late`` (delivered > 50 ms after
publication), ``acked`` (the writer's wait_for_all_acked result), ``rcvbuf_errors``.
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOPIC = '/bench/repair'
LATE_MS = 50.0
AFTER_WRITER_S = 4.0
"""How long the reader keeps listening after the writer left (s)."""
STARTUP_DEADLINE_S = 60.0
ACK_WAIT_S = 2.0
"""The writer's wait for its acknowledgements before it exits (s): what the nodes wait."""


def udp_counters():
    """``InDatagrams`` and ``RcvbufErrors`` of the Udp line of /proc/net/snmp (machine-wide)."""
    lines = [ln.split() for ln in Path('/proc/net/snmp').read_text().splitlines()
             if ln.startswith('Udp:')]
    values = dict(zip(lines[0][1:], (int(v) for v in lines[1][1:])))
    return values['InDatagrams'], values['RcvbufErrors']


def profile_with_rcvbuf(profile: Path, rcvbuf: int) -> str:
    """The profile's text with ``receiveBufferSize`` ``rcvbuf`` on its UDPv4 transport."""
    text = profile.read_text()
    # Fast DDS refuses a transport whose maxMessageSize (default 65500; the project's profile
    # sets its own) exceeds its buffer: one element, the smaller of the two
    limits = [int(v) for v in re.findall(r'<maxMessageSize>(\d+)</maxMessageSize>', text)]
    text = re.sub(r'\s*<maxMessageSize>\d+</maxMessageSize>', '', text)
    text = re.sub(r'\s*<receiveBufferSize>\d+</receiveBufferSize>', '', text)
    limit = min([rcvbuf, 65500] + limits)
    text, n = re.subn(r'(<type>UDPv4</type>)',
                      rf'\1\n      <receiveBufferSize>{rcvbuf}</receiveBufferSize>'
                      rf'\n      <maxMessageSize>{limit}</maxMessageSize>',
                      text, count=1)
    if n != 1:
        raise SystemExit(f'{profile}: no UDPv4 transport_descriptor to set receiveBufferSize on')
    return text


def _writer(n, rate_hz, burst, ack_wait_s):
    import rclpy
    from rclpy.duration import Duration
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from hydro_ftc.core import topics
    from hydro_ftc.ros import qos
    from hydro_ftc.ros.messages import RawCodec

    rclpy.init()
    node = Node('repair_writer')
    codec = RawCodec(topics.STATE_FIELDS)
    pub = node.create_publisher(Float64MultiArray, TOPIC, qos.SAMPLE_PUB)
    t_end = time.monotonic() + STARTUP_DEADLINE_S
    while pub.get_subscription_count() == 0:
        if time.monotonic() > t_end:
            raise SystemExit('writer: no reader appeared')
        time.sleep(0.05)
    time.sleep(1.0)  # let the reliable endpoints finish matching
    row = [0.0] * (len(topics.STATE_FIELDS) - 2)
    t0 = time.monotonic()
    for k in range(n):
        pub.publish(codec.encode(float(k), k / rate_hz, *row))
        if (k + 1) % burst == 0:
            delay = t0 + (k + 1) / rate_hz - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    t_ack = time.monotonic()
    acked = pub.wait_for_all_acked(Duration(seconds=ack_wait_s))
    print(json.dumps({'acked': bool(acked), 'ack_wait_s': time.monotonic() - t_ack}),
          flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def _reader(n):
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from hydro_ftc.core import topics
    from hydro_ftc.ros import qos
    from hydro_ftc.ros.messages import RawCodec

    rclpy.init()
    node = Node('repair_reader')
    codec = RawCodec(topics.STATE_FIELDS)
    got = []

    def on_data(data, info):
        k = int(codec.decode(data)[0])
        got.append((k, (info['received_timestamp'] - info['source_timestamp']) * 1e-6))
    node.create_subscription(Float64MultiArray, TOPIC, on_data, qos.OBSERVER_SUB, raw=True)
    seen = False
    t_start = time.monotonic()
    t_gone = None
    while True:
        rclpy.spin_once(node, timeout_sec=0.05)
        writers = node.count_publishers(TOPIC)
        if writers:
            seen = True
        elif seen and t_gone is None:
            t_gone = time.monotonic()
        if t_gone is not None and time.monotonic() - t_gone > AFTER_WRITER_S:
            break
        if not seen and time.monotonic() - t_start > STARTUP_DEADLINE_S:
            break
        if len(got) >= n and t_gone is not None:
            break
    node.destroy_node()
    rclpy.try_shutdown()
    delays = sorted(d for _, d in got)
    ks = {k for k, _ in got}
    last = max(ks) if ks else -1
    print(json.dumps({
        'received': len(ks), 'missing_tail': n - 1 - last,
        'max_delay_ms': round(delays[-1], 1) if delays else None,
        'p99_delay_ms': round(delays[int(0.99 * (len(delays) - 1))], 1) if delays else None,
        'late': sum(d > LATE_MS for d in delays)}), flush=True)


def measure(samples=6000, rate_hz=1000.0, burst=50, reader_rcvbuf=16384, profile=None,
            ack_wait_s=ACK_WAIT_S, env=None, timeout=120):
    """One writer/reader pair on a private domain; the merged result dict."""
    from hydro_ftc.graph_env import MARK_VAR, PROFILE_VAR, allocate_domain, graph_environment
    from hydro_ftc.graph_env import LOOPBACK_PROFILE
    profile = Path(profile or LOOPBACK_PROFILE)
    lease = allocate_domain()
    tmp = []
    try:
        base = graph_environment(base=env, lease=lease)
        envs = {}
        for role, rcvbuf in (('reader', reader_rcvbuf), ('writer', 0)):
            text = profile_with_rcvbuf(profile, rcvbuf) if rcvbuf else profile.read_text()
            f = tempfile.NamedTemporaryFile('w', suffix='.xml', delete=False)
            f.write(text)
            f.close()
            tmp.append(f.name)
            envs[role] = dict(base, **{PROFILE_VAR: f.name, MARK_VAR: f.name})
        procs = {}
        for role in ('reader', 'writer'):
            cmd = [sys.executable, str(Path(__file__).resolve()), '--role', role,
                   '--samples', str(samples), '--rate-hz', str(rate_hz), '--burst', str(burst),
                   '--ack-wait-s', str(ack_wait_s)]
            procs[role] = subprocess.Popen(cmd, env=envs[role], cwd=ROOT, text=True,
                                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        c0 = udp_counters()
        w_out, w_err = procs['writer'].communicate(timeout=timeout)
        r_out, r_err = procs['reader'].communicate(timeout=timeout)
        c1 = udp_counters()
        if procs['writer'].returncode or procs['reader'].returncode:
            raise RuntimeError(f'writer {procs["writer"].returncode}: {w_err[-2000:]}\n'
                               f'reader {procs["reader"].returncode}: {r_err[-2000:]}')
        result = {'samples': samples}
        result.update(json.loads(r_out.strip().splitlines()[-1]))
        result.update(json.loads(w_out.strip().splitlines()[-1]))
        result.update(in_datagrams=c1[0] - c0[0], rcvbuf_errors=c1[1] - c0[1])
        return result
    finally:
        for p in locals().get('procs', {}).values():
            if p.poll() is None:
                p.kill()
        for name in tmp:
            os.unlink(name)
        lease.release()


def main(argv=None):
    from hydro_ftc.graph_env import LOOPBACK_PROFILE
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--role', choices=('reader', 'writer'))
    ap.add_argument('--samples', type=int, default=6000)
    ap.add_argument('--rate-hz', type=float, default=1000.0)
    ap.add_argument('--burst', type=int, default=50,
                    help='samples published back to back, then a pause to keep the rate')
    ap.add_argument('--reader-rcvbuf', type=int, default=16384,
                    help='the reader UDP receive buffer (bytes; 0: the profile\'s)')
    ap.add_argument('--profile', type=Path, default=LOOPBACK_PROFILE,
                    help='Fast DDS profile both processes load (default: the shipped one)')
    ap.add_argument('--ack-wait-s', type=float, default=ACK_WAIT_S,
                    help='the writer\'s wait_for_all_acked before it exits (s; nodes: 2)')
    ap.add_argument('--runs', type=int, default=1)
    args = ap.parse_args(argv)
    if args.role == 'writer':
        _writer(args.samples, args.rate_hz, args.burst, args.ack_wait_s)
        return 0
    if args.role == 'reader':
        _reader(args.samples)
        return 0
    for _ in range(args.runs):
        print(json.dumps(measure(args.samples, args.rate_hz, args.burst, args.reader_rcvbuf,
                                 args.profile, args.ack_wait_s)), flush=True)
    return 0


if __name__ == '__main__':
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
