"""``hydro-ftc replay BAG --set ...``: re-run the detector over a recorded state stream.

Detector replay (no re-simulation, no ROS graph)::

    hydro-ftc replay BAG --set detector.persistence_s=0.01 --set design.eps3=2e5 [--json F]

The core detector stage (:class:`~hydro_ftc.core.engine.DetectorStage`, the one the detector
node runs, with its "no decision" rule), built from the run's parameters (``params.yaml`` beside
the bag) with the ``--set`` overrides applied and validated
(:func:`hydro_ftc.core.params.with_overrides`; only ``detector.*``, ``design.*`` and
``isolation.*`` keys), is fed the recorded ``/hydro/state`` samples in sample order. Reported
next to the recorded result: first detection, detection delay, alarm time before T_f, alarm
time, raw violation time, max V3/Vr (all by :func:`hydro_ftc.core.metrics.compute_metrics`), the
isolated fault class at the end and when it was reached
(:class:`hydro_ftc.core.isolation.IsolationSummary`, docs/isolation.md), every I_m transition,
and how many samples differ from the recorded I_m. ``isolation.*`` changes only the isolation
stage's decision (I_m does not depend on it); as with ``detector.*``, the recorded loop was
driven by the recorded decision (an FTC adapts only for an isolated internal leak), so after the
first detection a replay is not a new simulation. A third column re-runs the detector with the
*recorded* parameters: it must reproduce the recording exactly (a check of the bag and of the
replay). It does, sample for sample, for realtime runs with stalls, fail-safe episodes, live
injections and clears (test/test_graph_replay.py), because the replay runs the node's own
detector stage and takes what the detector knew from the recording: "no decision" from the
recorded states (``held_command_sample``: gaps, late commands) and the fail-safe episodes from
the recorded truth (``/hydro/plant_truth`` ``failsafe``); the ``/detector/clear`` calls from the
recorded I_m (:class:`DetectorReplay`).

What a replay can and cannot tell: the recorded states were produced by the recorded
controller. A ``design.*`` change here changes only the detector's V3 (39) and Vr (42)
(through k1, k2 = k2s1 + delta_d^2/(4 eps2), A_f, S_f, lambda = 2 min(k2s1/m, k3s1) and
eps = eps2 + eps3); the closed loop would also change in a new simulation. In particular
``design.delta_q`` (and ``design.k3s1`` for the control law, ``design.gamma``,
``theta_*``) enter the detector not at all or only through Vr: delta_q only sets the
controller's k3s2 = delta_q^2 / (4 eps3) (35), so replaying with another delta_q reproduces
the recorded alarms - to see its effect, simulate. ``detector.*`` keys do not affect the loop
until I_m first rises (the FTC adapts only while I_m = 1), so up to the first detection a
replay equals a simulation with those settings.

``hydro-ftc replay --publish`` (the bag player) is ``hydro_ftc/ros/bag_player.py``; the command
line of both is ``hydro_ftc/app/replay.py``.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, TextIO

import numpy as np

from .life_cycle import repair_rows
from ..core.engine import DetectorStage, outside_envelope
from ..core.isolation import IsolationSummary
from ..core.metrics import MetricsAccumulator, compute_metrics
from ..core.params import ParameterError, parse_assignment, with_overrides
from ..core.simulator import scenario_info
from ..core.topics import STATE_RECORD

if TYPE_CHECKING:
    from ..core.params import Scenario

ALLOWED_GROUPS = ('detector.', 'design.', 'isolation.')
DETECTION_KEYS = ('first_detection_s', 'detection_delay_s', 'alarm_time_before_fault_s',
                  'alarm_time_total_s', 'raw_violation_time_s', 'max_v3_over_vr')
ISOLATION_KEYS = ('isolated_class', 'isolation_time_s')
COMPARED_OUTPUTS = ('i_m', 'no_decision', 'raw_violation', 'fault_class', 'v3', 'vr',
                    'residual')
"""The detector-status fields a replay with the recorded parameters must reproduce
(:func:`outputs_differing`): the flags and the class exactly, V3, Vr, r to 1e-12 relative."""
FLOAT_RTOL = 1e-12
MAX_SHOWN_TRANSITIONS = 10


def parse_overrides(assignments: list[str]) -> dict[str, Any]:
    """``{key: value}`` of ``KEY=VALUE`` strings; only detector.*, design.* and isolation.*
    keys."""
    out = {}
    for text in assignments:
        key, value = parse_assignment(text)
        if not key.startswith(ALLOWED_GROUPS):
            raise ParameterError(f'--set {key!r}: a replay can only change detector.*, '
                                 f'design.* and isolation.* parameters (the states are '
                                 f'recorded)')
        out[key] = value
    return out


class DetectorReplay:
    """The detector stage of ``scenario`` (its trajectory, design and detector parameters):
    the same :class:`~hydro_ftc.core.engine.DetectorStage` the detector node runs, with its "no
    decision" rule - driven over recorded rows (:meth:`run`; it keeps its state across calls,
    the last sample seen included, so a stream of chunks gives the result of the whole trace).

    The recording's clears (``/detector/clear``) are applied where they happened: before every
    sample at which the recorded I_m falls while the recorded run latched (``recorded_latch``)
    or its raw violation still held - a fall the rule itself cannot make. (With the recorded
    parameters a clear at a fall the rule made itself changes nothing: the persistence count
    was reset there anyway.)
    """

    def __init__(self, scenario: Scenario, recorded_latch: bool | None = None) -> None:
        self.stage = DetectorStage(scenario)
        self.recorded_latch = (scenario.detector.latch if recorded_latch is None
                               else bool(recorded_latch))
        self.prev_i_m = False
        self.clears = 0

    @property
    def transitions(self) -> list:
        return self.stage.transitions

    def run(self, trace: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Outputs over the rows of ``trace`` (dict of arrays, in sample order)."""
        i_m = np.asarray(trace['i_m'], dtype=float) > 0.5
        raw = np.asarray(trace.get('raw_violation', np.zeros(len(i_m))), dtype=float) > 0.5
        prev = np.concatenate([[self.prev_i_m], i_m[:-1]])
        clears = prev & ~i_m & (raw | self.recorded_latch)
        if len(i_m):
            self.prev_i_m = bool(i_m[-1])
        self.clears += int(np.count_nonzero(clears))
        return detect(self.stage, trace, clears, repair_rows(trace))


def make_detector(scenario: Scenario, recorded_latch: bool | None = None) -> DetectorReplay:
    """The :class:`DetectorReplay` of ``scenario`` (``recorded_latch``: the recorded run's
    ``detector.latch``, default ``scenario``'s)."""
    return DetectorReplay(scenario, recorded_latch)


def held_command_samples(trace: Mapping[str, np.ndarray]) -> np.ndarray:
    """The ``held_command_sample`` of each recorded state - what the detector node read. A state
    without the field (a bag recorded before it existed) takes the fail-safe episodes from the
    recorded truth (``failsafe`` of /hydro/plant_truth: -1 where the plant held the fail-safe)
    and reads as the closed loop (k - 1) outside them."""
    k = np.asarray(trace['sample'], dtype=float)
    held = np.asarray(trace.get('held_command_sample', np.full(len(k), np.nan)), dtype=float)
    failsafe = np.nan_to_num(np.asarray(trace.get('failsafe', np.zeros(len(k))), dtype=float))
    return np.where(np.isfinite(held), held, np.where(failsafe > 0.5, -1.0, k - 1.0))


def outputs_differing(replayed: Mapping[str, np.ndarray], recorded: Mapping[str, np.ndarray]
                      ) -> dict[str, np.ndarray]:
    """{field: row indices where the replayed output differs from the recorded one} for each of
    :data:`COMPARED_OUTPUTS` both have, over the rows with a recorded value (flags and class
    exactly, V3, Vr, r beyond :data:`FLOAT_RTOL` relative)."""
    out = {}
    for f in COMPARED_OUTPUTS:
        if f not in replayed or f not in recorded:
            continue
        a = np.asarray(replayed[f], dtype=float)
        b = np.asarray(recorded[f], dtype=float)
        have = np.isfinite(b)
        if f in ('v3', 'vr', 'residual'):
            bad = ~(np.abs(a - b) <= FLOAT_RTOL * np.abs(b))
        else:
            bad = a != b
        out[f] = np.flatnonzero(have & bad)
    return out


def detect(stage: DetectorStage, trace: Mapping[str, np.ndarray], clears: Any = None,
           repairs: Any = None) -> dict[str, np.ndarray]:
    """Outputs of the detector stage ``stage`` over the rows of ``trace`` (dict of arrays, in
    sample order; ``stage`` keeps its state across calls - the last sample seen included - so
    a stream of chunks gives the result of the whole trace); ``clears``: rows before which the
    alarm is cleared (as ``/detector/clear`` does); ``repairs``: rows before which a repair is
    applied (as ``/detector/repair`` does, :func:`~hydro_ftc.core.detector.repaired_memory` at the
    row's time) where the stage's own rule (:func:`~hydro_ftc.core.engine.outside_envelope`) does
    not restart the bound there anyway (after the first row)."""
    n = len(trace['t_s'])
    out = {k: np.empty(n) for k in ('v3', 'vr', 'i_m', 'residual', 'raw_violation',
                                     'no_decision', 'fault_class')}
    names = [f for f in STATE_RECORD.fields if f != 'held_command_sample']
    cols = [np.asarray(trace[f], dtype=float).tolist() for f in names]
    cols.append(held_command_samples(trace).tolist())
    make = STATE_RECORD.record
    clears = np.zeros(n, bool) if clears is None else clears
    repairs = np.zeros(n, bool) if repairs is None else repairs
    for i, values in enumerate(zip(*cols)):
        if clears[i]:
            stage.clear()
        state = make(*values)
        if repairs[i] and stage.last_k >= 0 and not outside_envelope(
                int(state.sample), stage.last_k, state.held_command_sample)[0]:
            stage.repair(state.t_s)
        rec = stage.update(state)
        out['v3'][i], out['vr'][i], out['i_m'][i] = rec.v3, rec.vr, rec.i_m
        out['residual'][i], out['raw_violation'][i] = rec.residual, rec.raw_violation
        out['no_decision'][i] = rec.no_decision
        out['fault_class'][i] = rec.fault_class
    return out


def run_detector(trace: Mapping[str, np.ndarray], scenario: Scenario,
                 recorded_latch: bool | None = None) -> tuple[dict[str, np.ndarray], list]:
    """Detector outputs over the trace's recorded states: (arrays dict, transitions).

    Samples are taken in trace order (sample order); a gap in the recording is "no decision"
    (the stage's rule, as in the run), and so are the recorded fail-safe episodes; the
    recording's clears are applied (:class:`DetectorReplay`). To reproduce a run the rows must
    be the states the detector node processed - :func:`load_detector_inputs`, the analysis
    trace's rows.
    """
    det = make_detector(scenario, recorded_latch)
    out = det.run(trace)
    return out, list(det.transitions)


def transitions_of(trace: Mapping[str, np.ndarray]) -> list[tuple[float, bool]]:
    """[(t_s, bool)] of the changes of the trace's I_m (the initial False not counted)."""
    i_m = np.asarray(trace['i_m']) > 0.5
    t = np.asarray(trace['t_s'])
    prev = np.concatenate([[False], i_m[:-1]])
    return [(float(t[i]), bool(i_m[i])) for i in np.flatnonzero(i_m != prev)]


def isolation_summary(iso: IsolationSummary) -> dict[str, Any]:
    """The :data:`ISOLATION_KEYS` of ``iso``; all None when it saw no ``fault_class`` (a
    recording from before the isolation stage)."""
    if iso.last_code is None:
        return dict.fromkeys(ISOLATION_KEYS)
    res = iso.result()
    return {k: res[k] for k in ISOLATION_KEYS}


def detection_summary(trace: Mapping[str, np.ndarray], info: dict, transitions: list,
                      recorded: Mapping[str, np.ndarray] | None = None) -> dict[str, Any]:
    """Detection metrics (compute_metrics) + transitions (+ against ``recorded``:
    ``outputs_differing_from_recorded``, {field: samples} of :data:`COMPARED_OUTPUTS`, and its
    I_m count as ``samples_differing_from_recorded``)."""
    m = compute_metrics(trace, info)
    out = {k: m[k] for k in DETECTION_KEYS}
    iso = IsolationSummary()
    iso.add(trace)
    out.update(isolation_summary(iso))
    out['transitions'] = [{'t_s': t, 'i_m': bool(f)} for t, f in transitions]
    if recorded is not None:
        differ = {f: int(len(rows)) for f, rows in outputs_differing(trace, recorded).items()}
        out['samples_differing_from_recorded'] = differ.get('i_m', 0)
        out['outputs_differing_from_recorded'] = differ
    return out


def replay_detector(trace: Mapping[str, np.ndarray], scenario: Scenario,
                    overrides: dict[str, Any]) -> dict[str, Any]:
    """Replay result of an in-memory trace: ``{'overrides', 'recorded', 'recorded_params',
    'replay'}``."""
    new = with_overrides(scenario, overrides)
    result = {'overrides': dict(overrides),
              'recorded': detection_summary(trace, scenario_info(scenario),
                                            transitions_of(trace))}
    for name, scen in (('recorded_params', scenario), ('replay', new)):
        outputs, trans = run_detector(trace, scen, scenario.detector.latch)
        replayed = dict(trace, **outputs)
        result[name] = detection_summary(replayed, scenario_info(scen), trans, trace)
    return result


class _StreamReplay:
    """The replay of :func:`replay_detector`, fed chunk by chunk (bounded memory)."""

    def __init__(self, scenario: Scenario, overrides: dict[str, Any]) -> None:
        self.scenarios = {'recorded_params': scenario,
                          'replay': with_overrides(scenario, overrides)}
        T = scenario.sim.control_period_s
        self.acc = {'recorded': MetricsAccumulator(T)}
        self.iso = {'recorded': IsolationSummary()}
        self.det = {}
        self.outputs_differ: dict[str, dict[str, int]] = {}
        for name, scen in self.scenarios.items():
            self.acc[name] = MetricsAccumulator(T)
            self.iso[name] = IsolationSummary()
            self.det[name] = make_detector(scen, scenario.detector.latch)
            self.outputs_differ[name] = {}   # the outputs the bag has (an old one: no class)
        self.recorded_transitions = []
        self.prev = False
        self.envelopes: dict[str, Any] = {}  # for the what-if figure (replay --out)

    def keep_envelopes(self, duration_s: float, period_s: float) -> None:
        """Also keep the min/max envelope (bounded memory) of V3, Vr, I_m recorded and
        replayed, for :func:`plot_what_if`."""
        from .plots import Decimator
        self.envelopes = {name: Decimator(duration_s, 2000, period_s)
                          for name in ('recorded', 'replay')}

    def add(self, chunk: dict[str, np.ndarray]) -> None:
        if self.envelopes:
            pick = ('t_s', 'v3', 'vr', 'i_m')
            self.envelopes['recorded'].add({k: chunk[k] for k in pick if k in chunk})
        self.acc['recorded'].add(chunk)
        self.iso['recorded'].add(chunk)
        i_m = np.asarray(chunk['i_m']) > 0.5
        prev = np.concatenate([[self.prev], i_m[:-1]])
        t = np.asarray(chunk['t_s'])
        self.recorded_transitions += [(float(t[i]), bool(i_m[i]))
                                      for i in np.flatnonzero(i_m != prev)]
        if len(i_m):
            self.prev = bool(i_m[-1])
        for name, det in self.det.items():
            out = det.run(chunk)
            if name in self.envelopes:
                both = dict(chunk, **out)
                self.envelopes[name].add({k: both[k] for k in ('t_s', 'v3', 'vr', 'i_m')
                                          if k in both})
            self.acc[name].add(dict(chunk, **out))
            self.iso[name].add(dict(chunk, **out))
            for f, rows in outputs_differing(out, chunk).items():
                self.outputs_differ[name][f] = self.outputs_differ[name].get(f, 0) + len(rows)

    def result(self, overrides: dict[str, Any]) -> dict[str, Any]:
        def summary(name: str, transitions: list) -> dict[str, Any]:
            m = self.acc[name].result()
            out = {k: m[k] for k in DETECTION_KEYS}
            out.update(isolation_summary(self.iso[name]))
            out['transitions'] = [{'t_s': t, 'i_m': bool(f)} for t, f in transitions]
            if name in self.outputs_differ:
                differ = dict(self.outputs_differ[name])
                out['samples_differing_from_recorded'] = differ.get('i_m', 0)
                out['outputs_differing_from_recorded'] = differ
            return out
        res = {'overrides': dict(overrides),
               'recorded': summary('recorded', self.recorded_transitions)}
        for name, det in self.det.items():
            res[name] = summary(name, list(det.transitions))
        return res


def load_detector_inputs(bag_dir: str | Path, params_path: str | Path | None = None) -> Any:
    """The BagRun of ``bag_dir`` whose ``trace`` rows are the detector node's inputs: every
    recorded state that has a recorded detector status (the node publishes one for each state
    it processes, and only for those), in sample order - with the controller's fields NaN where
    the controller computed nothing (a stopped controller: the plant's fail-safe), z1 and y_ref
    rebuilt from the state. These are the analysis trace's rows
    (:data:`~hydro_ftc.analysis.trace_from_bag.ROW_TOPICS`); on main ebe8f36 the analysis also
    needed a controller status, and the replay fed its trace skipped states the node's
    isolation stage had filtered (issue 14)."""
    from .trace_from_bag import load_run
    return load_run(bag_dir, params_path, keep_trace=True, plot_points=None)


def replay_bag(bag_dir: str | Path, overrides: dict[str, Any],
               params_path: str | Path | None = None, envelopes: bool = False
               ) -> tuple[dict[str, Any], Any]:
    """Replay over a bag in one streaming pass: (result, BagRun). The rows are the detector
    node's inputs (:func:`load_detector_inputs`); the ``recorded`` column is computed over the
    same rows. ``envelopes``: ``result['envelopes']`` holds the decimated V3/Vr/I_m traces,
    recorded and replayed (for :func:`plot_what_if`)."""
    from .trace_from_bag import load_bag_scenario, load_run
    scenario, _, _ = load_bag_scenario(bag_dir, params_path)
    with_overrides(scenario, overrides)  # validate before reading the bag
    stream = _StreamReplay(scenario, overrides)
    if envelopes:
        stream.keep_envelopes(scenario.sim.duration_s, scenario.sim.control_period_s)
    run = load_run(bag_dir, params_path, on_chunk=stream.add, plot_points=None)
    result = stream.result(overrides)
    if envelopes:
        result['envelopes'] = {k: d.result() for k, d in stream.envelopes.items()}
    return result, run


def plot_what_if(result: dict[str, Any], path: Path, title: str = '') -> Path:
    """The what-if of a detector replay: V3 and Vr (log axis) as recorded and as replayed with
    the overrides, and each one's alarm I_m = 1 as a band (recorded above, replayed below)."""
    from . import plots
    plt = plots.plt
    env = result['envelopes']
    change = ', '.join(f'{k}={v}' for k, v in result['overrides'].items()) or 'no change'
    fig, ax = plt.subplots(figsize=(8, 4.8))
    band = ax.get_xaxis_transform()
    pos = np.concatenate([np.asarray(env[n][k], float) for n in env for k in ('v3', 'vr')])
    pos = pos[np.isfinite(pos) & (pos > 0)]
    floor = float(np.percentile(pos, 1.0)) if len(pos) else 1e-12
    for name, col, lab, (y0, y1) in (('recorded', 'tab:blue', 'recorded', (0.95, 1.0)),
                                     ('replay', 'tab:purple', f'replay ({change})',
                                      (0.89, 0.94))):
        tr = env[name]
        t = np.asarray(tr['t_s'])
        v3 = np.clip(np.asarray(tr['v3'], float), floor, None)
        ax.semilogy(t, v3, color=col, lw=0.7, label=f'V3 (39), {lab}')
        ax.semilogy(t, np.clip(np.asarray(tr['vr'], float), floor, None), color=col, lw=1.4,
                    ls='--', label=f'Vr (42), {lab}')
        on = np.isfinite(np.asarray(tr['i_m'], float)) & (np.asarray(tr['i_m'], float) > 0.5)
        for n, (a, b, _) in enumerate(plots.on_spans(t, on)):
            ax.fill_between([a, b], y0, y1, transform=band, color=col, alpha=0.7, lw=0,
                            label=f'I_m = 1 (45), {lab}' if n == 0 else None)
    lo, hi = ax.get_ylim()
    ax.set_ylim(floor, hi * 50)  # room for the two alarm bands above the curves
    ax.set_xlabel('time t (s)')
    ax.set_ylabel('V3, Vr (-, log scale)')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper center', bbox_to_anchor=(0.5, -0.14), fontsize=7, ncol=2,
              frameon=False)
    ax.set_title(f'{title}: detector replay, what if {change}' if title
                 else f'detector replay, what if {change}', fontsize=9)
    return plots._finish(fig, path)


def _fmt(v: Any) -> str:
    if v is None:
        return '-'
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


def format_result(result: dict[str, Any], out: TextIO | None = None) -> None:
    """Print the three-column comparison (on ``out``, default: sys.stdout at the call)."""
    out = sys.stdout if out is None else out
    cols = ('recorded', 'recorded_params', 'replay')
    heads = ('recorded', 'replay, recorded params', 'replay, ' + (', '.join(
        f'{k}={v}' for k, v in result['overrides'].items()) or 'no change'))
    rows = [(k, *[_fmt(result[c].get(k)) for c in cols]) for k in DETECTION_KEYS + ISOLATION_KEYS]
    rows.append(('transitions', *[str(len(result[c]['transitions'])) for c in cols]))
    rows.append(('samples != recorded I_m', '-',
                 *[str(result[c]['samples_differing_from_recorded']) for c in cols[1:]]))
    rows.append(('samples != recorded class', '-',
                 *[_fmt(result[c].get('outputs_differing_from_recorded', {}).get('fault_class'))
                   for c in cols[1:]]))
    widths = [max(len(r[i]) for r in rows + [('', *heads)]) for i in range(4)]
    line = '  '.join(f'{{:<{widths[0]}}}' if i == 0 else f'{{:>{w}}}'
                     for i, w in enumerate(widths))
    print(line.format('', *heads), file=out)
    for r in rows:
        print(line.format(*r), file=out)
    for c, h in zip(cols, heads):
        trans = result[c]['transitions']
        shown = ', '.join(f'{tr["t_s"]:.4f} s -> {int(tr["i_m"])}'
                          for tr in trans[:MAX_SHOWN_TRANSITIONS])
        more = f' (+{len(trans) - MAX_SHOWN_TRANSITIONS} more)' \
            if len(trans) > MAX_SHOWN_TRANSITIONS else ''
        print(f'transitions, {h}: {shown or "none"}{more}', file=out)
