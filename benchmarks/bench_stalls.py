"""False alarms after a stall, swept over where it falls and how long it lasts (issue 14).

    .venv/bin/python benchmarks/bench_stalls.py [--who plant|controller] [--failsafe zero|hold]
        [--periods 50,100,200,350,500] [--first 1000] [--last 7000] [--step 500]
        [--published-count] [--hold-damping K_D]

The realtime loop emulated without ROS (``test/test_engine_stalls.py::emulate_realtime``: the
graph's stages and the plant's command watchdog, one tick per period, the controller answering
at once), fault-free scenario, 8 s; one stall per run. Prints a row per stall length, one mark
per start sample (``A``: I_m rose, ``.``: no alarm), and the count. ``--published-count``: the
watchdog of main 7906308, which counted published samples, so a stall of the plant itself held
the last command over the whole stall. A benchmark: nothing is asserted. Measured
(docs/notes.md §4 "Hardening, No decision"): 7906308's rule 21 of 65 plant stalls with an alarm, the
plant's clock 0 of 65 (and 0 of 60 from 1250); ``--failsafe hold`` with the proportional
hold of 8408267 (``--hold-damping 0``) 17 of 60 from 1250, plant or controller stall alike;
the damped hold (20 V s/m, the default since) 0 of 60, plant or controller stall.
"""
import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def published_count_watchdog():
    """The watchdog of 7906308: unanswered published samples, checked once per tick."""
    from hydro_ftc.core.engine import CommandWatchdog

    class PublishedCount(CommandWatchdog):
        def advance(self, stage, until_k, u_held_v, command_sample):
            tripped = False
            if not self.active and self.unanswered >= self.timeout_samples:
                self.active = tripped = True
                self.trips += 1
                self.failsafe.trip(stage.x[0])
            while stage.k < until_k:
                self.apply_period(stage, u_held_v, command_sample)
            self.unanswered += 1  # one sample published per tick
            return tripped
    return PublishedCount


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--who', choices=('plant', 'controller'), default='plant')
    ap.add_argument('--failsafe', choices=('zero', 'hold'), default='zero')
    ap.add_argument('--periods', default='50,100,200,350,500')
    ap.add_argument('--first', type=int, default=1000)
    ap.add_argument('--last', type=int, default=7000)
    ap.add_argument('--step', type=int, default=500)
    ap.add_argument('--published-count', action='store_true')
    ap.add_argument('--hold-damping', type=float, default=None,
                    help='failsafe hold: damping k_d (V s/m; default: the parameter default; 0 '
                         'is the proportional hold of main 8408267)')
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT / 'test'))
    from test_engine_stalls import emulate_realtime

    from hydro_ftc.core.engine import CommandWatchdog
    from hydro_ftc.core.params import load_scenario, with_overrides
    scenario = with_overrides(load_scenario(ROOT / 'config' / 'scenarios' / 'fault_free.yaml'),
                              {'sim.duration_s': 8.0})
    watchdog = published_count_watchdog() if args.published_count else CommandWatchdog
    starts = range(args.first, args.last + 1, args.step)
    t0, alarms, runs = time.monotonic(), 0, 0
    print(f'{args.who} stalls, failsafe {args.failsafe}, watchdog '
          f'{"published samples (7906308)" if args.published_count else "plant clock"}; '
          f'starts {args.first}..{args.last} step {args.step}')
    for n in (int(p) for p in args.periods.split(',')):
        marks = ''
        for at in starts:
            records, _, _ = emulate_realtime(scenario, at, n, who=args.who,
                                             failsafe=args.failsafe, watchdog=watchdog,
                                             hold_damping_vspm=args.hold_damping)
            alarm = any(r.i_m > 0.5 for r in records)
            marks += 'A' if alarm else '.'
            alarms += alarm
            runs += 1
        print(f'  {n:4d} periods: {marks}', flush=True)
    print(f'{alarms} of {runs} runs with a false alarm ({time.monotonic() - t0:.0f} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
