"""CPU cost of the live ``plot_bridge`` at 1 kHz (prints figures; not a test).

    .venv/bin/python benchmarks/bench_plot_bridge.py [--duration 20] [--every 1]

Starts ``hydro-ftc run config/scenarios/case2.yaml --mode realtime --no-record`` for
``--duration`` simulated seconds on a private domain and, beside it, ``hydro-ftc plot-bridge
--every N``; reports the bridge's CPU time per simulated second (from /proc/PID/stat), its
messages published and the run's RTF line. Also the offline figure: encoding one
JointState per row in this process (``PlotSeries.encode_rows``).
"""
import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hydro_ftc.bag.plot_series import PLOT_SERIES  # noqa: E402
from hydro_ftc.graph_env import allocate_domain, graph_environment  # noqa: E402

TICK = os.sysconf('SC_CLK_TCK')


def cpu_s(pid):
    with open(f'/proc/{pid}/stat') as f:
        parts = f.read().rsplit(')', 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / TICK


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--duration', type=float, default=20.0)
    ap.add_argument('--every', type=int, default=1)
    args = ap.parse_args()
    rows = np.random.default_rng(1).random((20000, len(PLOT_SERIES['/hydro/plant_truth'].fields)))
    t = time.perf_counter()
    PLOT_SERIES['/hydro/plant_truth'].encode_rows(rows)
    enc = (time.perf_counter() - t) / len(rows) * 1e6
    print(f'encode: {enc:.2f} us per JointState (14 fields), in-process')
    py = str(ROOT / '.venv' / 'bin' / 'python')
    with allocate_domain() as lease:
        env = graph_environment(lease=lease)
        bridge = subprocess.Popen([py, '-m', 'hydro_ftc.ros.plot_bridge_node', '--every',
                                   str(args.every)], env=env, cwd=ROOT,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  start_new_session=True)
        time.sleep(2.0)
        c0 = cpu_s(bridge.pid)
        run = subprocess.run([py, '-m', 'hydro_ftc.app.cli', 'run', 'config/scenarios/case2.yaml',
                              '--mode', 'realtime', '--no-record', '--out',
                              f'/tmp/bench_plot_bridge_{os.getpid()}', '--set',
                              f'sim.duration_s={args.duration}'],
                             env=env, cwd=ROOT, capture_output=True, text=True)
        c1 = cpu_s(bridge.pid)
        bridge.send_signal(signal.SIGINT)
        out = bridge.communicate(timeout=30)[0]
    rtf = [ln for ln in run.stderr.splitlines() if 'RTF' in ln][-1:] or ['(no RTF line)']
    print(f'run exit {run.returncode}; last progress: {rtf[0].strip()}')
    print(f'plot_bridge --every {args.every}: {c1 - c0:.2f} CPU s over {args.duration:g} s of '
          f'a realtime 1 kHz run = {100 * (c1 - c0) / args.duration:.1f} % of a core')
    print('bridge log: ' + ' | '.join(ln.strip() for ln in out.splitlines()[-2:]))


if __name__ == '__main__':
    main()
