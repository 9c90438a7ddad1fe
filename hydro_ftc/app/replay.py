"""``hydro-ftc replay``: the command line of the detector replay and of the bag player.

    hydro-ftc replay BAG --set detector.persistence_s=0.01 [--set ...] [--json F] [--out DIR]
    hydro-ftc replay BAG --publish [--rate R] [--topics T ...] [--wait-s S] [--quiet]
                                   [--domain-id N | --current-domain]

``--set`` re-runs the core detector stage over the recorded states (``hydro_ftc/analysis/
replay.py``, no ROS); ``--publish`` republishes the recorded messages with their timing
(``hydro_ftc/ros/bag_player.py``). By default the player publishes on a free domain of its own
(:func:`hydro_ftc.graph_env.allocate_domain`, printed on stderr), so that replaying a bag never
feeds a graph running on this machine by accident (its old samples would be stray traffic,
issue 14); ``--domain-id N`` publishes on N, ``--current-domain`` on the current
``ROS_DOMAIN_ID`` (0 if unset). Localhost discovery either way. Progress on stderr
(:class:`hydro_ftc.app.progress.PublishProgress`; ``--quiet``: only the closing line). Exit
codes: 0, 2 bad input, 130 interrupted (and :data:`hydro_ftc.output.EXIT_OUTPUT` for an output
refused or not written).
"""
from __future__ import annotations

import argparse
import json
import os
import sys


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='hydro-ftc replay',
                                 description='re-run the detector over a bag, or publish it')
    ap.add_argument('bag')
    ap.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                    help='detector.*, design.* or isolation.* override for the detector replay')
    ap.add_argument('--params', default=None, help="the run's parameter file "
                    '(default: params.yaml beside the bag)')
    ap.add_argument('--json', default=None, help='also write the replay result to this file')
    ap.add_argument('--out', default=None,
                    help='detector replay: write replay.json and the what-if figure '
                         '(what_if.png: V3/Vr and I_m recorded and replayed) into this '
                         'directory')
    ap.add_argument('--force', action='store_true',
                    help='replace an existing --json file or the replay files in --out')
    ap.add_argument('--map', default=None, help='a driver\'s bag: the mapping file of its '
                    'topics (hydro_ftc/analysis/mapped_replay.py; needs --params, the model)')
    ap.add_argument('--fault-at', type=float, default=None, metavar='S',
                    help='--map: the known fault onset (s): report the detection delay')
    ap.add_argument('--publish', action='store_true', help='publish the recorded messages')
    ap.add_argument('--rate', type=float, default=1.0, help='publish speed factor (2 = 2x)')
    ap.add_argument('--topics', nargs='+', default=None, help='publish only these topics')
    ap.add_argument('--quiet', action='store_true',
                    help='--publish: no progress lines (the closing line stays)')
    ap.add_argument('--wait-s', type=float, default=3.5,
                    help='discovery time before the first message is published (s; default '
                    '3.5: finding a participant took more than 2 s in 1 of 2 measured runs, '
                    'within the 3 s announcement period): publishing starts once every topic '
                    'has a subscriber, or after this, and at least 0.5 s after the last '
                    'subscriber was seen')
    where = ap.add_mutually_exclusive_group()
    where.add_argument('--domain-id', type=int, default=None,
                       help='ROS_DOMAIN_ID to publish on (default: a free one, printed)')
    where.add_argument('--current-domain', action='store_true',
                       help='publish on the current ROS_DOMAIN_ID (0 if unset), e.g. into a '
                            'running monitor or graph, on purpose')
    return ap


def main(argv: list[str] | None = None) -> int:
    """``hydro-ftc replay``; returns the exit code (0, 2 bad input, 130 interrupted)."""
    args = _parser().parse_args(argv)
    if args.map and not args.publish:   # a driver's bag (issue 31)
        if not args.params:
            print('hydro-ftc replay: --map needs --params (the model and thresholds the '
                  'detector runs with, e.g. the file of hydro-ftc identify)', file=sys.stderr)
            return 2
        from ..analysis.mapped_replay import main as mapped_main
        return mapped_main(args)
    if args.publish:
        if args.set:
            print('hydro-ftc replay: --publish and --set are exclusive', file=sys.stderr)
            return 2
        from ..bag.metadata import bag_extent
        from ..graph_env import apply_to_current_process
        from ..ros.bag_player import publish_bag
        from .progress import PublishProgress
        from ..analysis.trace_from_bag import resolve_bag
        try:
            args.bag = str(resolve_bag(args.bag))  # also a run directory or the .mcap file
        except FileNotFoundError as exc:
            print(f'hydro-ftc replay: {exc}', file=sys.stderr)
            return 2
        lease = None
        if args.domain_id is None and not args.current_domain:
            from ..graph_env import allocate_domain
            lease = allocate_domain()
        domain = lease.domain_id if lease is not None else args.domain_id
        if domain is not None:
            os.environ['ROS_DOMAIN_ID'] = str(domain)
        env = apply_to_current_process(domain_id=0)  # localhost; the environment's, else 0
        said = env['ROS_DOMAIN_ID']
        print(f'hydro-ftc replay: publishing on ROS_DOMAIN_ID={said}' + (
            ', a free domain of its own (nothing reaches a graph running here by accident); '
            f'listen with ROS_DOMAIN_ID={said}, or pass --current-domain or --domain-id N'
            if lease is not None else ''), file=sys.stderr, flush=True)
        try:
            wanted = set(args.topics) if args.topics else None
            total, span_s = bag_extent(args.bag, wanted)
            publish_bag(args.bag, PublishProgress(total, span_s, args.rate, quiet=args.quiet),
                        args.rate, args.topics, args.wait_s)
        except ValueError as exc:
            print(f'hydro-ftc replay: {exc}', file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print('hydro-ftc replay: interrupted', file=sys.stderr)
            return 130
        finally:
            if lease is not None:
                lease.release()
        return 0
    from ..analysis.replay import format_result, parse_overrides, plot_what_if, replay_bag
    from ..analysis.trace_from_bag import BagContentError
    from ..core.params import ParameterError
    from ..output import EXIT_OUTPUT, OutputError, Staged, check_output, write_text
    try:  # refused before the bag is read
        for target, kind in ((args.json, 'file'), (args.out, 'dir')):
            if target:
                check_output(target, kind, [args.bag, args.params], args.force,  # type: ignore
                             entries=('replay.json', 'what_if.png'))
    except OutputError as exc:
        print(f'hydro-ftc replay: {exc}', file=sys.stderr)
        return EXIT_OUTPUT
    try:
        overrides = parse_overrides(args.set)
        result, run = replay_bag(args.bag, overrides, args.params, envelopes=bool(args.out))
    except (FileNotFoundError, ParameterError, BagContentError) as exc:
        print(f'hydro-ftc replay: {exc}', file=sys.stderr)
        return 2
    envelopes = result.pop('envelopes', None)
    result['bag'] = str(run.bag_dir)
    result['warnings'] = list(run.warnings)
    for w in run.warnings:
        print(f'warning: {w}', file=sys.stderr)
    format_result(result)
    text = json.dumps(result, indent=2)
    try:
        if args.json:
            write_text(args.json, text, [args.bag, args.params], args.force)
        if args.out:
            with Staged(args.out, 'dir', [args.bag, args.params], args.force,
                        entries=('replay.json', 'what_if.png')) as stage:
                (stage.path / 'replay.json').write_text(text)
                plot_what_if({**result, 'envelopes': envelopes}, stage.path / 'what_if.png',
                             run.scenario.name)
            print(f'what-if figure: {stage.out / "what_if.png"}', file=sys.stderr)
    except OutputError as exc:
        print(f'hydro-ftc replay: {exc}', file=sys.stderr)
        return EXIT_OUTPUT
    return 0


if __name__ == '__main__':
    sys.exit(main())
