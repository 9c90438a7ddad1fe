"""``hydro-ftc design-threshold --from-bag FAULT_FREE [--map MAP.yaml] [--params P.yaml]
[--out calibrated.yaml]``: delta_q / eps3 / persistence from the detector's own margins on a
fault-free recording (:mod:`hydro_ftc.core.calibrate`, issue 31 part 3), not from a noise
model.

The recording is a driver's bag (``--map``) or a hydro_ftc bag; ``--params`` the model the
detector runs with (the identified file of ``hydro-ftc identify``; default: the bag's own
parameters, or config/hydro_ftc.yaml with ``--map``). Prints the choice as YAML and
``--set`` options, the evidence per persistence candidate and the exposure it was checked
on; ``--out`` writes the parameter file with the choice in place (through the one writer,
no overwrite without ``--force``), ``--json`` the evidence.
"""
from __future__ import annotations

import json
import math
import sys
from typing import Any

from ..core.calibrate import DEFAULT_MARGIN, DEFAULT_PERSISTENCE, calibrate, detector_margins

PROG = 'hydro-ftc design-threshold --from-bag'


def add_arguments(ap: Any) -> None:
    """The --from-bag options of design-threshold's parser."""
    g = ap.add_argument_group('thresholds from a fault-free recording (--from-bag)')
    g.add_argument('--from-bag', metavar='BAG', default=None,
                   help='choose delta_q / eps3 / persistence from the detector\'s own margins '
                        'on this fault-free recording (no campaign, no --leak-lpm)')
    g.add_argument('--map', default=None, help='mapping file of a driver\'s topics')
    g.add_argument('--params', default=None, help='the model (e.g. the identified file)')
    g.add_argument('--margin', type=float, default=DEFAULT_MARGIN,
                   help='no alarm on the recording even with eps = eps2 + eps3 divided by this '
                        f'(default {DEFAULT_MARGIN:g})')
    g.add_argument('--json', default=None, help='write the evidence to this file')
    g.add_argument('--force', action='store_true', help='replace --out / --json')


def result(cal: Any, duration_s: float) -> dict:
    return {'choice': cal.choice, 'recorded': cal.recorded, 'margin': cal.margin,
            'candidates': cal.candidates, 'exposure_s': cal.decision_s,
            'no_decision_s': cal.no_decision_s, 'recording_s': duration_s,
            'alarms_at_choice': cal.alarms_at_choice,
            'peak_v3_over_vr': cal.peak_ratio,
            'false_alarms_per_h_upper95': cal.fa_per_h_upper95}


def main(args: Any) -> int:
    """``design-threshold --from-bag``; exit 0 with a setting, 1 without, 2 bad input."""
    from ..analysis.trace_from_bag import BagContentError
    from ..analysis.recording import parameters_text, recording_trace
    from ..core.mapping import MappingError
    from ..core.params import ParameterError
    from ..output import EXIT_OUTPUT, OutputError, check_output, write_text
    from .design_threshold import choice_yaml, set_line
    if not (args.margin >= 1.0 and math.isfinite(args.margin)):
        print(f'{PROG}: --margin {args.margin}: must be >= 1', file=sys.stderr)
        return 2
    inputs = [args.from_bag, args.map, args.params]
    try:
        for target in (args.out, args.json):
            if target:
                check_output(target, 'file', inputs, args.force)
    except OutputError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return EXIT_OUTPUT
    persistence = args.persistence if args.persistence_given else list(DEFAULT_PERSISTENCE)
    try:
        trace, scenario, _, notes = recording_trace(args.from_bag, args.map, args.params)
        margins = detector_margins(trace, scenario)
        cal = calibrate(margins, scenario.design.delta_q, persistence, args.margin)
    except (FileNotFoundError, ParameterError, MappingError, BagContentError,
            ValueError) as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 2
    for n in notes:
        print(f'note: {n}', file=sys.stderr)
    duration = float(trace['t_s'][-1] - trace['t_s'][0]) if len(trace['t_s']) else 0.0
    res = result(cal, duration)
    print(f'thresholds from {args.from_bag}: no alarm on {cal.decision_s:.1f} s of decisions '
          f'({cal.no_decision_s:.3f} s no decision) even with eps / {cal.margin:g}; peak V3/Vr '
          f'{cal.peak_ratio:.3g} (t >= 1 s); false alarms <= {cal.fa_per_h_upper95:.3g} per '
          f'hour (95 %, none in the exposure)')
    print(choice_yaml(cal.choice))
    print(f'--set options: {set_line(cal.choice)}')
    from ..core.calibrate import EPS3_FLOOR
    if cal.choice['design.eps3'] <= EPS3_FLOOR:
        print(f'note: eps2 = {scenario.design.eps2:g} alone keeps the recording free of alarms; '
              f'eps3 is its floor {EPS3_FLOOR:g}: more sensitivity needs a smaller design.eps2 '
              f'(the controller\'s k2s2 of (29): simulate it)')
    print('persistence (s)  smallest eps3 without an alarm at the margin (N^2/s)')
    for c in cal.candidates:
        print(f'{c["detector.persistence_s"]:>15g}  {c["eps3_min"]:.4g}')
    try:
        if args.out:
            values = {**scenario.flat(), **cal.choice}
            comments = {k: f'design-threshold --from-bag (was {v:g})'
                        for k, v in {**cal.recorded,
                                     'detector.persistence_s':
                                         scenario.detector.persistence_s}.items()}
            text = parameters_text(values, [
                f'hydro-ftc design-threshold --from-bag {args.from_bag}',
                f'thresholds checked on {cal.decision_s:.1f} s fault-free (margin '
                f'{cal.margin:g}, peak V3/Vr {cal.peak_ratio:.3g})'], comments)
            print(f'parameters: {write_text(args.out, text, inputs, args.force)}',
                  file=sys.stderr)
        if args.json:
            write_text(args.json, json.dumps(res, indent=1) + '\n', inputs, args.force)
    except OutputError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return EXIT_OUTPUT
    return 0 if cal.alarms_at_choice == 0 else 1
