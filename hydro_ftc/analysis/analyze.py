"""``hydro-ftc analyze BAG [--out DIR] [--params FILE] [--no-plots]``.

Reads only the bag, in one streaming pass without ROS (and the run's ``params.yaml`` beside
it, see :mod:`hydro_ftc.analysis.trace_from_bag`) and writes into DIR (default
``<run dir>/report``, where main.sh puts it too):

* ``metrics.json`` - :func:`hydro_ftc.core.metrics.compute_metrics` of the rebuilt trace (the same
  keys and, for the same samples, the same numbers as ``hydro-ftc simulate``), plus
  ``scenario``, ``controller``, ``timing`` (gaps, order, log-time period jitter, state->command
  latency, malformed messages, NaN/inf counts), ``fault_flag_transitions`` (as recorded on
  /hydro/fault_flag, log time s and value) and ``warnings`` (also printed: gaps, skipped
  messages, NaN/inf, a missing /hydro/plant_truth);
* the figures of :func:`hydro_ftc.analysis.plots.plot_run` (from the min/max envelope, so memory
stays
  bounded) and ``report.md`` / ``report.html``; ``--no-plots`` never imports matplotlib.

Exit code 0 for a readable bag (with or without warnings), 2 for a missing or unreadable bag
or one without the required topics.
"""
from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Any, TextIO

from ..core.params import ParameterError
from ..index_page import announce, write_run_index
from ..output import EXIT_OUTPUT, is_run_record, publish_report
from .trace_from_bag import BagContentError, BagRun, load_run

OUTPUT_ENTRIES = ('metrics.json', 'report.html', 'report.md', 'tracking.png', 'input.png')
"""Entries every analysis writes into --out (the figures per controller come in addition)."""


def default_out(bag_dir: Path, name: str = 'report') -> Path:
    """``<run dir>/<name>`` for ``<run dir>/bag``, else ``<bag dir>_<name>``."""
    bag_dir = Path(bag_dir).resolve()
    if bag_dir.name == 'bag':
        return bag_dir.parent / name
    return bag_dir.parent / f'{bag_dir.name}_{name}'


def run_label(run: BagRun) -> str:
    """'FTC' / 'NRC' from the run's design.controller."""
    return run.scenario.design.controller.upper()


def flag_transitions(run: BagRun) -> list:
    """[{log_time_s, i_m}] of the recorded /hydro/fault_flag changes (first message included)."""
    return list(run.flag_transitions)


def fault_class_decisions(run: BagRun | str | Path) -> list[dict]:
    """The run's recorded ``/hydro/fault_class`` messages (issue 17, docs/isolation.md; of a
    :class:`BagRun` or a bag: only the run's own, :func:`~hydro_ftc.analysis.trace_from_bag.
    recorded_run`) as rows an engineer reads: time, class, confidence, size, and the residual
    numbers behind it. Empty if the bag has none (recorded before the isolation stage, or not
    recorded)."""
    from .trace_from_bag import recorded_run, resolve_bag
    rows = []
    try:
        decisions = (run.fault_classes if isinstance(run, BagRun)
                     else recorded_run(resolve_bag(run)).fault_classes)
        for d in decisions:
            ev = d.get('evidence') or {}
            flow, force = ev.get('flow') or {}, ev.get('force') or {}
            rows.append({
                'decided at (s)': d.get('t_s'), 'class': d.get('class'),
                'confidence': d.get('confidence'),
                'size': ', '.join(f'{k} = {v:.4g}' for k, v in (d.get('fault_size') or {}).items()),
                'theta_hat adapting': d.get('adapting_theta_hat'),
                'best flow hypothesis': flow.get('best'),
                'its share of the continuity residual': flow.get('explained_best'),
                'RSS ratio to the runner-up': flow.get('rss_ratio'),
                'RMS continuity residual (L/min)': flow.get('rms_residual_lpm'),
                'force offset (N)': force.get('offset_n'),
                'friction change (relative)': force.get('friction_change')})
    except (OSError, ValueError, AttributeError):
        return []
    return rows


def timing_rows(timing: dict) -> list[dict]:
    """Compact per-topic rows of a ``timing`` section, for the report.

    With simulated log times (``log_clock == 'sim'``, a lockstep run) the periods, jitter and
    latencies are simulated time, not loop timing: only the message counts are shown."""
    rows = []
    for topic, st in timing['topics'].items():
        lat = timing['latency_from_state'].get(topic, {})
        row = {
            'topic': topic, 'messages': st['messages'], 'rows': st.get('rows', st['messages']),
            'missing samples': st['missing'],
            'duplicates': st['duplicates'], 'out of order': st['out_of_order']}
        if timing.get('log_clock') == 'sim':
            rows.append(row)
            continue
        rows.append({
            **row,
            'period median (ms)': _ms(st['log_period']['median_s']),
            'jitter p99 (ms)': _ms(st['log_jitter']['p99_s']),
            'jitter max (ms)': _ms(st['log_jitter']['max_s']),
            'latency from state median (ms)': _ms(lat.get('median_s')),
            'latency p99 (ms)': _ms(lat.get('p99_s')),
            'latency max (ms)': _ms(lat.get('max_s')),
        })
    return rows


def timing_heading(timing: dict) -> str:
    """Heading of the per-topic timing table (says when there is no wall-clock timing)."""
    if timing.get('log_clock') == 'sim':
        return 'Messages per topic (lockstep run: no wall-clock loop timing in this bag)'
    return 'Loop timing per topic (wall clock)'


def false_alarm_count(run: BagRun, metrics: dict) -> int | None:
    """Rises of the recorded /hydro/fault_flag while no fault was in force (outside every
    episode of ``metrics['episodes']``; all of them in a fault-free run), or None without
    recorded transitions."""
    from .verdict import false_alarm_rises, fault_episodes
    trans = metrics.get('fault_flag_transitions') or []
    if not trans:
        return None
    n, _ = false_alarm_rises([t['log_time_s'] for t in trans], [t['i_m'] for t in trans],
                             fault_episodes(metrics))
    return n


def verdict_of(run: BagRun, metrics: dict) -> list[str]:
    """The verdict sentences of a recorded run (:func:`hydro_ftc.analysis.verdict.run_verdict`)."""
    from .life_cycle import life_cycle_sentence
    from .verdict import isolation_sentence, run_verdict
    f = run.scenario.fault
    lines = run_verdict(metrics, run.scenario.design.controller, (f.ct, f.mu, f.t_f_s),
                        false_alarm_count(run, metrics))
    life = life_cycle_sentence(metrics.get('life_cycle', {}).get('events', []),
                               run.life_cycle)
    if life:
        lines.append(life)
    lines.append(isolation_sentence(fault_class_decisions(run.bag_dir)))
    # a partial run (interrupted, or a bag still being written) says so first
    return ([run.partial] if run.partial else []) + lines


class ChunkProgress:
    """``on_chunk`` callback of :func:`load_run` printing how far a long bag is read (at most
    every ``every_s`` wall seconds; nothing for a bag read faster than that)."""

    def __init__(self, expected_samples: int, stream: TextIO | None = None, every_s: float = 2.0,
                 prefix: str = 'analyze') -> None:
        import time
        self.n = max(int(expected_samples), 1)
        self.stream = stream or sys.stderr
        self.every_s = every_s
        self.prefix = prefix
        self._clock = time.monotonic
        self.t0 = self._last = self._clock()
        self.printed = 0

    def __call__(self, chunk: dict) -> None:
        now = self._clock()
        if now - self._last < self.every_s or not len(chunk['sample']):
            return
        self._last = now
        done = float(chunk['sample'][-1]) + 1
        frac = min(done / self.n, 1.0)
        el = now - self.t0
        eta = el * (1 - frac) / frac if frac > 0 else float('nan')
        print(f'{self.prefix}: {100 * frac:5.1f} % of {self.n:,} samples read, {el:.0f} s '
              f'elapsed, about {eta:.0f} s left', file=self.stream, flush=True)
        self.printed += 1


def _ms(v: float | None) -> float | None:
    return None if v is None else v * 1e3


def analysis_metrics(run: BagRun) -> dict[str, Any]:
    """metrics.json content of a run."""
    m = run.metrics()
    m['timing'] = run.timing
    m['fault_flag_transitions'] = flag_transitions(run)
    m['bag'] = str(run.bag_dir)
    m['params_file'] = str(run.params_path) if run.params_path else None
    m['warnings'] = list(run.warnings)
    m['life_cycle'] = life_cycle_record(run, m)
    return m


def life_cycle_record(run: BagRun, metrics: dict) -> dict[str, Any]:
    """metrics.json ``life_cycle``: the time-ordered ``events`` (episode onsets, detections and
    ends, repairs, acknowledgements; :func:`hydro_ftc.analysis.life_cycle.life_cycle_events`)
    and the counts of repairs and acknowledgements."""
    from .life_cycle import life_cycle_events
    from .verdict import fault_episodes
    found = run.life_cycle
    return {'events': life_cycle_events(fault_episodes(metrics), found),
            'n_repairs': found.get('n_repairs', 0),
            'n_acknowledgements': found.get('n_acknowledgements', 0)}


def _json_default(obj: Any) -> Any:
    try:
        return obj.item()  # numpy scalars
    except AttributeError:
        return str(obj)


def write_json(path: Path, data: Any) -> None:
    """Write JSON (numpy scalars converted)."""
    Path(path).write_text(json.dumps(data, indent=2, default=_json_default))


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='hydro-ftc analyze',
                                 description='metrics, figures and report of a recorded run')
    ap.add_argument('bag', help='bag directory (rosbag2: metadata.yaml + .mcap), a run '
                    'directory holding bag/ (hydro-ftc run --out DIR), or the bag\'s .mcap')
    ap.add_argument('--out', default=None, help='output directory (default <run>/report)')
    ap.add_argument('--params', default=None,
                    help='parameter file of the run (default: params.yaml beside the bag)')
    ap.add_argument('--no-plots', action='store_true', help='write metrics.json only')
    ap.add_argument('--force', action='store_true',
                    help='replace the files of an earlier analysis in --out (metrics.json, '
                         'report.*, the figures); nothing else there is touched')
    return ap


def _progress_for(bag: str, params: str | None) -> ChunkProgress | None:
    """A :class:`ChunkProgress` for the run's expected samples (None if unknown: the load
    itself then says what is wrong)."""
    try:
        from .trace_from_bag import load_bag_scenario
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            scen, _, _ = load_bag_scenario(bag, params)
        return ChunkProgress(scen.n_samples)
    except Exception:  # noqa: BLE001 - progress is optional
        return None


def main(argv: list[str] | None = None) -> int:
    """Analyze a bag; return the exit code (0 ok, 2 bad input)."""
    args = _parser().parse_args(argv)
    progress = _progress_for(args.bag, args.params)
    try:
        run = load_run(args.bag, args.params, plot_points=None if args.no_plots else 2000,
                       on_chunk=progress)
    except (FileNotFoundError, ParameterError, BagContentError) as exc:
        print(f'hydro-ftc analyze: {exc}', file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else default_out(run.bag_dir)
    stage = publish_report('hydro-ftc analyze', out, lambda d: _write_outputs(args, run, d),
                           [args.bag, run.bag_dir, args.params], args.force, OUTPUT_ENTRIES)
    if stage is None:
        return EXIT_OUTPUT
    if is_run_record(stage.out.parent / 'run.json'):  # RUN/report: the run's page links it
        announce(write_run_index, stage.out.parent, lambda text: print(text, file=sys.stderr))
    return 0


def _write_outputs(args: argparse.Namespace, run: BagRun, out: Path) -> Path | None:
    """metrics.json, the figures and the report into ``out`` (the staged directory); the
    verdict on stderr. Returns the report's path (None with --no-plots)."""
    report = None
    metrics = analysis_metrics(run)
    write_json(out / 'metrics.json', metrics)
    for w in run.warnings:
        print(f'warning: {w}', file=sys.stderr)
    label = run_label(run)
    cmd = run.timing.get('state_to_command_latency') or {}
    theta = metrics['theta_hat_final']
    print(f'{run.scenario.name} [{label}]: {metrics["samples"]} samples, first detection '
          f'{metrics["first_detection_s"]} s, theta_hat '
          f'{"-" if theta is None else format(theta, ".4g")}', file=sys.stderr)
    for line in verdict_of(run, metrics):
        print(f'  {line}', file=sys.stderr)
    if cmd.get('count') and run.timing.get('log_clock') != 'sim':
        # with simulated log times (lockstep) the latency says nothing about wall-clock timing
        print(f'  state->command latency median {cmd["median_s"] * 1e3:.3f} ms, p99 '
              f'{cmd["p99_s"] * 1e3:.3f} ms, max {cmd["max_s"] * 1e3:.3f} ms', file=sys.stderr)
    if not args.no_plots:
        from . import plots
        title = f'{run.scenario.name} (bag)'
        figures = plots.plot_run({label: run.plot_trace}, out, title, run.onset_s,
                                 detections={label: metrics.get('first_detection_s')})
        core = {k: v for k, v in metrics.items()
                if k not in ('timing', 'fault_flag_transitions', 'warnings', 'life_cycle')}
        sections: list[tuple[str, Any]] = []  # (heading, text or table rows)
        sections.append((timing_heading(run.timing), timing_rows(run.timing)))
        if run.timing.get('note'):
            sections.append(('Clock of the log times', run.timing['note']))
        decisions = fault_class_decisions(run)
        if decisions:
            sections.append(('Fault isolation: recorded /hydro/fault_class decisions '
                             '(docs/isolation.md)', decisions))
        life = metrics['life_cycle']
        if life['n_repairs'] or life['n_acknowledgements']:
            sections.append(('Fault life cycle: episodes, repairs, acknowledgements '
                             '(docs/architecture.md "Repair and acknowledgement")', [
                                 {'time (s)': e['t_s'], 'event': e['event'],
                                  'episode': e['episode'] if e['episode'] is not None else '-',
                                  'what': e['detail']} for e in life['events']]))
        if metrics['fault_flag_transitions']:
            sections.append(('Recorded /hydro/fault_flag transitions', [
                {'log time from the first state (s)': t['log_time_s'],
                 'fault flag I_m': int(bool(t['i_m']))}
                for t in metrics['fault_flag_transitions']]))
        report = plots.write_report(out, f'hydro_ftc analyze: {title}', {label: core},
                                    figures, sections, verdict=verdict_of(run, metrics),
                                    warnings=run.warnings)
    return report


if __name__ == '__main__':
    sys.exit(main())
