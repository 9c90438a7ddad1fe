"""``hydro-ftc replay BAG --map MAP.yaml --params P.yaml [--fault-at S] [--json F]``: the
detector over a driver's bag (issue 31).

The bag's signals become the project's trace through the mapping
(:func:`hydro_ftc.analysis.mapped_bag.load_mapped_trace`), and the detector node's own stage
(:class:`~hydro_ftc.core.engine.DetectorStage`, with its "no decision" rule and the isolation
stage) decides on every sample (:func:`hydro_ftc.analysis.replay.detect`) with the model and
thresholds of ``--params`` (the identified and calibrated file). A late or missing sample is a
gap in the trace: "no decision", never a fault. Printed: the samples and their span, the
samples of no decision, the first alarm and every I_m transition, the alarm time, the time
with V3 > Vr, the peak V3/Vr, the isolated class at the end; with ``--fault-at S`` (the known
onset of a test) the alarm time before it and the detection delay.
"""
from __future__ import annotations

import json
import sys
from typing import Any, Dict, Mapping, Optional

import numpy as np

MAX_SHOWN = 10


def summary(trace: Mapping[str, np.ndarray], out: Mapping[str, np.ndarray], period_s: float,
            fault_at_s: Optional[float] = None) -> Dict[str, Any]:
    """The detection summary of the detector outputs ``out`` over ``trace``'s rows."""
    from ..core.isolation import CLASSES
    t = np.asarray(trace['t_s'], dtype=float)
    i_m = np.asarray(out['i_m']) > 0.5
    prev = np.concatenate([[False], i_m[:-1]])
    trans = [{'t_s': float(t[i]), 'i_m': bool(i_m[i])} for i in np.flatnonzero(i_m != prev)]
    nd = np.asarray(out['no_decision']) > 0.5
    ratio = np.where(~nd & (t >= 1.0), np.asarray(out['v3']) / np.asarray(out['vr']), 0.0)
    k = np.asarray(trace['sample'], dtype=float)
    first = float(t[np.argmax(i_m)]) if i_m.any() else None
    code = int(out['fault_class'][-1]) if len(t) else 0
    res: Dict[str, Any] = {
        'samples': int(len(t)), 'span_s': float(t[-1] - t[0]) if len(t) else 0.0,
        'missing_samples': int(k[-1] - k[0] + 1 - len(k)) if len(k) else 0,
        'no_decision_samples': int(nd.sum()), 'first_alarm_s': first,
        'alarm_time_s': float(i_m.sum() * period_s),
        'raw_violation_time_s': float((np.asarray(out['raw_violation']) > 0.5).sum()
                                      * period_s),
        'max_v3_over_vr': float(ratio.max()) if len(ratio) else 0.0,
        'isolated_class_at_end': CLASSES[code] if 0 <= code < len(CLASSES) else str(code),
        'transitions': trans}
    if fault_at_s is not None:
        before = i_m & (t < fault_at_s)
        after = np.flatnonzero(i_m & (t >= fault_at_s))
        res['fault_at_s'] = fault_at_s
        res['alarm_time_before_fault_s'] = float(before.sum() * period_s)
        res['detection_delay_s'] = float(t[after[0]] - fault_at_s) if len(after) else None
    return res


def format_summary(res: Mapping[str, Any], out: Any = None) -> None:
    out = sys.stdout if out is None else out
    for key in ('samples', 'span_s', 'missing_samples', 'no_decision_samples', 'first_alarm_s',
                'alarm_time_s', 'raw_violation_time_s', 'max_v3_over_vr',
                'isolated_class_at_end', 'fault_at_s', 'alarm_time_before_fault_s',
                'detection_delay_s'):
        if key in res:
            v = res[key]
            print(f'{key:<28} {"-" if v is None else (f"{v:.6g}" if isinstance(v, float) else v)}',
                  file=out)
    trans = res['transitions']
    shown = ', '.join(f'{tr["t_s"]:.4f} s -> {int(tr["i_m"])}' for tr in trans[:MAX_SHOWN])
    more = f' (+{len(trans) - MAX_SHOWN} more)' if len(trans) > MAX_SHOWN else ''
    print(f'transitions: {shown or "none"}{more}', file=out)


def main(args: Any) -> int:
    """``replay BAG --map``: exit 0, 2 on bad input or a wrong mapping."""
    from ..core.engine import DetectorStage
    from ..core.mapping import MappingError, load_mapping
    from ..core.params import ParameterError, load_scenario, with_overrides
    from ..output import EXIT_OUTPUT, OutputError, check_output, write_text
    from .mapped_bag import load_mapped_trace
    from .replay import detect, parse_overrides
    from .trace_from_bag import BagContentError
    prog = 'hydro-ftc replay'
    inputs = [args.bag, args.map, args.params]
    try:
        if args.json:
            check_output(args.json, 'file', inputs, args.force)
    except OutputError as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        return EXIT_OUTPUT
    try:
        mapping = load_mapping(args.map)
        scenario = with_overrides(load_scenario(args.params), parse_overrides(args.set))
        if abs(scenario.sim.control_period_s - mapping.period_s) > 1e-12:
            raise MappingError(f'{args.map}: key \'period_s\' {mapping.period_s:g} s differs '
                               f'from sim.control_period_s {scenario.sim.control_period_s:g} '
                               f's of the parameters')
        trace, notes = load_mapped_trace(args.bag, mapping, scenario.plant.ki_apv)
        out = detect(DetectorStage(scenario), trace)
    except (FileNotFoundError, ParameterError, MappingError, BagContentError) as exc:
        print(f'{prog}: {exc}', file=sys.stderr)
        return 2
    for n in notes:
        print(f'note: {n}', file=sys.stderr)
    res = summary(trace, out, mapping.period_s, args.fault_at)
    res['bag'] = str(args.bag)
    res['notes'] = notes
    format_summary(res)
    if args.json:
        try:
            write_text(args.json, json.dumps(res, indent=1) + '\n', inputs, args.force)
        except OutputError as exc:
            print(f'{prog}: {exc}', file=sys.stderr)
            return EXIT_OUTPUT
    return 0
