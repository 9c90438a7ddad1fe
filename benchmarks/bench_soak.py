"""Soak benchmark: a long realtime run with periodic live fault injection and clearing.

Run from the repository root::

    .venv/bin/python benchmarks/bench_soak.py [--duration 3600] [--period 60] [--hold 10]

Starts ``hydro-ftc run config/scenarios/fault_free.yaml --mode realtime --set
sim.duration_s=D`` (with the recorder) on a domain id reserved with
:func:`hydro_ftc.graph_env.allocate_domain`, joins the graph with a probe node (confined like
every hydro_ftc process) and, every ``--period`` s of the plant's time (first at ``--first``):
sets ``fault.ct`` on /plant through its SetParameters service, ``--hold`` s later calls
``/plant/clear_fault`` and, ``--settle`` s after that, ``/detector/clear`` (std_srvs/Trigger;
the alarm latches). Meanwhile it samples the RSS of every process of the run
(``/proc/<pid>/status`` VmRSS) and the plant's state->command latency from ``/diagnostics``
(``latency_ms_median`` / ``latency_ms_p99`` per window). At the end it reads the bag's
``/hydro/detector_status`` (``i_m`` column, :func:`hydro_ftc.bag.cdr.decode_rows`) and prints:
RSS growth per process (MB/h, least-squares slope after the first 10 % of the run), latency
drift (p99 over the window p99s of the first vs the last 10 %), the I_m transitions expected
(one rise per injection, one fall per completed clear) and seen, the exit codes.
``--json FILE`` writes the result. :func:`soak` is also what the short test calls.
"""
import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hydro_ftc.graph_env import allocate_domain, graph_environment  # noqa: E402

SCENARIO = ROOT / 'config' / 'scenarios' / 'fault_free.yaml'


def rss_mb(pid):
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def run_processes(launcher_pid):
    """{name: pid} of the launcher and its children (name from ``-m hydro_ftc.ros.X_node``)."""
    out = {'launcher': launcher_pid}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
            ppid = int(stat.rsplit(')', 1)[1].split()[1])
            if ppid != launcher_pid:
                continue
            argv = (entry / 'cmdline').read_bytes().split(b'\0')
        except (OSError, ValueError, IndexError):
            continue
        name = next((a.decode().rsplit('.', 1)[-1].removesuffix('_node') for a in argv
                     if a.startswith(b'hydro_ftc.ros.')), entry.name)
        out[name] = int(entry.name)
    return out


def slope_per_hour(samples):
    """Least-squares slope (MB/h) of [(t_s, mb)] after the first 10 % (warm-up) of the run."""
    if len(samples) < 3:
        return None
    t_end = samples[-1][0]
    pts = [(t, m) for t, m in samples if t >= 0.1 * t_end] or samples
    if len(pts) < 2:
        return None
    n = len(pts)
    mt = sum(t for t, _ in pts) / n
    mm = sum(m for _, m in pts) / n
    var = sum((t - mt) ** 2 for t, _ in pts)
    if var <= 0:
        return None
    return 3600.0 * sum((t - mt) * (m - mm) for t, m in pts) / var


def percentile(values, q):
    vals = sorted(v for v in values if v == v)
    if not vals:
        return None
    i = min(len(vals) - 1, max(0, int(round(q / 100.0 * (len(vals) - 1)))))
    return vals[i]


def flag_transitions(bag_dir):
    """[(t_s, new I_m)] of the recorded /hydro/detector_status (first sample not counted)."""
    from hydro_ftc.core import topics
    from hydro_ftc.bag.reader import read_messages
    from hydro_ftc.bag.cdr import decode_rows
    fields = list(topics.DETECTOR_STATUS_FIELDS)
    i_t, i_m = fields.index('t_s'), fields.index('i_m')
    rows = []
    for msg in read_messages(str(bag_dir), topics=[topics.DETECTOR_STATUS]):
        _, data = decode_rows(msg.data, fields)
        rows.extend((float(r[i_t]), int(r[i_m] > 0.5)) for r in data)
    rows.sort()
    out, last = [], None
    for t, flag in rows:
        if last is not None and flag != last:
            out.append((t, flag))
        last = flag
    return out, len(rows)


class Probe:
    """The benchmark's node: /diagnostics listener and the fault/clear service clients."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rcl_interfaces.srv import SetParameters
        from std_srvs.srv import Trigger
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self.context = Context()  # its own: the caller (a test session) may have rclpy running
        rclpy.init(context=self.context)
        self.rclpy = rclpy
        self.node = rclpy.create_node('soak_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.set_param = self.node.create_client(SetParameters, '/plant/set_parameters')
        self.clear_fault = self.node.create_client(Trigger, '/plant/clear_fault')
        self.detector_clear = self.node.create_client(Trigger, '/detector/clear')
        self.diag = []  # (t_s plant, median ms, p99 ms)
        self.t_s = None
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.pending = []  # (label, future)
        self.log = []

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name != 'hydro_ftc/plant':
                continue
            kv = {v.key: v.value for v in st.values}
            try:
                t_s = float(kv.get('t_s', 'nan'))
                med = float(kv.get('latency_ms_median', 'nan'))
                p99 = float(kv.get('latency_ms_p99', 'nan'))
            except ValueError:
                continue
            if kv.get('sample', '0') != '0' and t_s == t_s:
                self.t_s = t_s
                self.diag.append((t_s, med, p99))

    def spin(self, timeout=0.1):
        self.executor.spin_once(timeout_sec=timeout)
        for label, fut in list(self.pending):
            if fut.done():
                self.pending.remove((label, fut))
                res = fut.result()
                if hasattr(res, 'results'):
                    ok, why = all(r.successful for r in res.results), [
                        r.reason for r in res.results if not r.successful]
                else:
                    ok, why = bool(getattr(res, 'success', False)), getattr(res, 'message', res)
                self.log.append((self.t_s, label, ok, str(why)))

    def inject(self, ct):
        from rclpy.parameter import Parameter
        from rcl_interfaces.srv import SetParameters
        req = SetParameters.Request()
        req.parameters = [Parameter('fault.ct', value=float(ct)).to_parameter_msg()]
        self.pending.append(('inject', self.set_param.call_async(req)))

    def trigger(self, which):
        from std_srvs.srv import Trigger
        client = self.clear_fault if which == 'clear_fault' else self.detector_clear
        self.pending.append((which, client.call_async(Trigger.Request())))

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


def soak(duration, period=60.0, hold=10.0, settle=5.0, first=10.0, ct=4.5e-7,
         rss_every=5.0, out=None, record=True, log=print, extra_args=()):
    """Run the soak; returns the result dict (see the module docstring)."""
    out = Path(out or f'runs/soak-{time.strftime("%Y%m%d-%H%M%S")}').resolve()
    lease = allocate_domain()
    try:
        env = graph_environment(lease=lease)  # also confines this process (the probe)
        os.environ['ROS_DOMAIN_ID'] = env['ROS_DOMAIN_ID']  # a user's own id is kept
        cmd = [sys.executable, '-m', 'hydro_ftc.app.cli', 'run', str(SCENARIO),
               '--mode', 'realtime',
               '--set', f'sim.duration_s={duration:g}', '--out', str(out), *extra_args]
        if not record:
            cmd.append('--no-record')
        out.parent.mkdir(parents=True, exist_ok=True)
        run_log = open(str(out) + '.log', 'w')
        run = subprocess.Popen(cmd, env=env, stdout=run_log, stderr=subprocess.STDOUT,
                               pass_fds=[lease.fd])
        probe = Probe()
        rss = {}
        schedule = []  # (t_s due, action)
        k = 0
        while first + k * period + hold + settle < duration - 1.0:
            t0 = first + k * period
            schedule += [(t0, 'inject'), (t0 + hold, 'clear_fault'),
                         (t0 + hold + settle, 'detector_clear')]
            k += 1
        done_actions = []
        next_rss = 0.0
        wall0 = time.monotonic()
        try:
            while run.poll() is None:
                probe.spin(0.1)
                now = time.monotonic() - wall0
                if now >= next_rss:
                    next_rss = now + rss_every
                    for name, pid in run_processes(run.pid).items():
                        mb = rss_mb(pid)
                        if mb is not None:
                            rss.setdefault(name, []).append((now, mb))
                while schedule and probe.t_s is not None and probe.t_s >= schedule[0][0]:
                    due, action = schedule.pop(0)
                    if action == 'inject':
                        probe.inject(ct)
                    else:
                        probe.trigger(action)
                    done_actions.append((due, probe.t_s, action))
                    log(f'[soak] t = {probe.t_s:8.2f} s  {action}')
            for _ in range(20):
                probe.spin(0.05)
        finally:
            if run.poll() is None:
                run.send_signal(2)
                run.wait(60)
            probe.close()
        rc = run.wait()
    finally:
        lease.release()
    result = {'out': str(out), 'domain_id': int(env['ROS_DOMAIN_ID']), 'run_exit_code': rc,
              'duration_s': duration, 'actions': done_actions, 'service_results': probe.log}
    try:
        run_json = json.loads((out / 'run.json').read_text())
        result['exit_codes'] = run_json.get('exit_codes')
    except (OSError, ValueError):
        result['exit_codes'] = None
    result['rss_mb'] = {n: {'first': s[0][1], 'last': s[-1][1], 'max': max(m for _, m in s),
                            'samples': len(s), 'mb_per_h': slope_per_hour(s)}
                        for n, s in rss.items()}
    diag = probe.diag
    if diag:
        t_end = diag[-1][0]
        head = [p for t, _, p in diag if t <= 0.1 * t_end]
        tail = [p for t, _, p in diag if t >= 0.9 * t_end]
        result['latency_ms'] = {
            'windows': len(diag),
            'p99_first_10pct': percentile(head, 99), 'p99_last_10pct': percentile(tail, 99),
            'median_first_10pct': percentile([m for t, m, _ in diag if t <= 0.1 * t_end], 50),
            'median_last_10pct': percentile([m for t, m, _ in diag if t >= 0.9 * t_end], 50)}
    injected = sum(1 for _, _, a in done_actions if a == 'inject')
    cleared = sum(1 for _, _, a in done_actions if a == 'detector_clear')
    result['transitions_expected'] = {'rise': injected, 'fall': cleared}
    if record and (out / 'bag').is_dir():
        trans, n_rows = flag_transitions(out / 'bag')
        result['detector_status_rows'] = n_rows
        result['transitions_seen'] = {'rise': sum(1 for _, f in trans if f == 1),
                                      'fall': sum(1 for _, f in trans if f == 0)}
        result['transitions'] = trans
        # every injection raised I_m (or found it raised) before its clear; every detector
        # clear dropped it; anything else is reported as an extra transition
        inj = [t for _, t, a in done_actions if a == 'inject']
        clr = [t for _, t, a in done_actions if a == 'detector_clear']
        matched = set()
        detected = []
        for a in inj:
            rise = next((i for i, (t, f) in enumerate(trans) if f == 1 and a <= t <= a + hold),
                        None)
            before = [f for t, f in trans if t < a]
            already = bool(before and before[-1] == 1)
            detected.append(rise is not None or already)
            if rise is not None:
                matched.add(rise)
        cleared_seen = []
        for c in clr:
            fall = next((i for i, (t, f) in enumerate(trans)
                         if f == 0 and c - 0.1 <= t <= c + 0.5), None)
            cleared_seen.append(fall is not None)
            if fall is not None:
                matched.add(fall)
        result['every_injection_detected'] = all(detected)
        # I_m already 1 at the injection (an earlier alarm, e.g. a false one): not a test of it
        result['injections_masked'] = sum(
            1 for a in inj if [f for t, f in trans if t < a][-1:] == [1])
        result['every_clear_seen'] = all(cleared_seen)
        result['extra_transitions'] = [tr for i, tr in enumerate(trans) if i not in matched]
    return result


def report(res, out=print):
    out(f'soak {res["duration_s"]:g} s, out {res["out"]}, domain {res["domain_id"]}, '
        f'run exit {res["run_exit_code"]}, nodes {res.get("exit_codes")}')
    out('RSS per process (MB): first -> last (max), growth after warm-up')
    for name, r in sorted(res['rss_mb'].items()):
        slope = 'n/a' if r['mb_per_h'] is None else f'{r["mb_per_h"]:+.2f} MB/h'
        out(f'  {name:<11} {r["first"]:7.1f} -> {r["last"]:7.1f} ({r["max"]:.1f})  {slope}')
    lat = res.get('latency_ms')
    if lat:
        out(f'state->command latency: p99 first 10 % {lat["p99_first_10pct"]} ms, last 10 % '
            f'{lat["p99_last_10pct"]} ms; median {lat["median_first_10pct"]} -> '
            f'{lat["median_last_10pct"]} ms ({lat["windows"]} diagnostics windows)')
    out(f'I_m transitions expected {res["transitions_expected"]}, seen '
        f'{res.get("transitions_seen")}, every injection detected '
        f'{res.get("every_injection_detected")} ({res.get("injections_masked")} found I_m '
        f'already 1), every clear seen {res.get("every_clear_seen")}')
    extra = res.get('extra_transitions') or []
    out(f'extra transitions (not caused by an injection or a clear): {len(extra)} '
        f'{[(round(t, 3), f) for t, f in extra[:10]]}')


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--duration', type=float, default=3600.0, help='run length, s')
    ap.add_argument('--period', type=float, default=60.0, help='inject every PERIOD s')
    ap.add_argument('--hold', type=float, default=10.0, help='fault on for HOLD s')
    ap.add_argument('--settle', type=float, default=5.0,
                    help='s between /plant/clear_fault and /detector/clear')
    ap.add_argument('--first', type=float, default=10.0, help='first injection at, s')
    ap.add_argument('--ct', type=float, default=4.5e-7, help='fault.ct injected, m^3/(s sqrt(Pa))')
    ap.add_argument('--rss-every', type=float, default=5.0, help='RSS sampling period, s')
    ap.add_argument('--out', help='run directory (default runs/soak-STAMP)')
    ap.add_argument('--json', help='write the result to this file')
    args = ap.parse_args(argv)
    res = soak(args.duration, args.period, args.hold, args.settle, args.first, args.ct,
               args.rss_every, args.out)
    report(res)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1, default=str))
    ok = (res['run_exit_code'] == 0 and res.get('every_injection_detected')
          and res.get('every_clear_seen'))
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
