"""Rebuild a run's trace (:data:`~hydro_ftc.metrics.TRACE_FIELDS`) and loop timing from a bag.

Sources, joined by the sample index k (field 0 of every per-sample message, see
:mod:`hydro_ftc.topics`):

=====================  ===================================================================
``/hydro/state``       sample, t_s, y_m, v_mps, a_mps2, p1_pa, p2_pa, xv_a (required)
``/hydro/controller_status``  theta_hat, leak_lpm_est, z1_m, z2_mps, z3_n, u_unsat_v,
                       ftc_active (required)
``/hydro/detector_status``    v3, vr, i_m, residual, raw_violation (required)
``/hydro/command``     u_v (the saturated u_k; NaN where absent)
``/hydro/plant_truth`` q_leak_lpm, ct_true, eta (if absent: NaN, metrics of the truth are NaN)
=====================  ===================================================================

Derived with the core, never re-implemented: ``y_ref_m`` = x_1d(t_k) of the run's trajectory
(:func:`hydro_ftc.trajectory.make_trajectory`), ``fault_leak_lpm`` by
:func:`hydro_ftc.simulator.plant_truth` on a :class:`~hydro_ftc.plant.Plant` placed at the
recorded state. The run's parameters come from ``params.yaml`` next to the bag (the launcher
writes ``DIR/params.yaml`` and records ``DIR/bag``), or inside the bag directory, or
``--params``; without any, the defaults (with a warning in :attr:`BagRun.warnings`).

Join rule: the trace holds the samples present in *all three required topics* (first copy of a
duplicated sample wins), in sample order; every sample missing from a topic is reported in
the ``timing`` section (``missing`` count and the first indices), so a lossy bag is visible
rather than silently patched.

Messages are 1-row or batched (:mod:`hydro_ftc.topics`; ``/hydro/plant_truth`` and
``/hydro/controller_status`` come in batches of ``batch`` rows): every row is one sample and
carries the log time of its message.

Timing (:func:`timing_stats`), per topic: message and row counts, whether it is batched,
duplicates, out-of-order arrivals (a sample index lower than one already received, in
log-time order), missing sample indices against 0 .. n-1 of the run, period of the message
log times (median/p99/max/min) and its jitter |period - r T| for a message of r rows
(median/p99/max); and latency from the state of sample k to each of the command, controller
and detector messages of the same k (log time difference; median, p99, max, min), for
1-row topics only (a batch is published when its last row is, so its log time says nothing
about the loop's latency). Log times are whatever the recorder used (sim time with ``use_sim_time``, else
system time); :func:`timing_stats` records the bag's ``use_sim_time`` for the reader.
"""
from __future__ import annotations

import warnings as _warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..bag.metadata import read_metadata_file
from ..bag.reader import read_messages
from ..metrics import TRACE_FIELDS, compute_metrics
from ..params import load_scenario
from ..plant import Plant
from ..simulator import plant_truth, scenario_info
from ..topics import (COMMAND, COMMAND_FIELDS, CONTROLLER_STATUS, CONTROLLER_STATUS_FIELDS,
                      DETECTOR_STATUS, DETECTOR_STATUS_FIELDS, FAULT_FLAG, PLANT_TRUTH,
                      PLANT_TRUTH_FIELDS, STATE, STATE_FIELDS)
from ..trajectory import make_trajectory

REQUIRED_TOPICS = (STATE, CONTROLLER_STATUS, DETECTOR_STATUS)
OPTIONAL_TOPICS = (COMMAND, PLANT_TRUTH)
DEFAULT_FIELDS = {STATE: STATE_FIELDS, CONTROLLER_STATUS: CONTROLLER_STATUS_FIELDS,
                  DETECTOR_STATUS: DETECTOR_STATUS_FIELDS, COMMAND: COMMAND_FIELDS,
                  PLANT_TRUTH: PLANT_TRUTH_FIELDS}
PARAMS_FILE = 'params.yaml'
MAX_LISTED_GAPS = 20

# trace field <- (topic, message field)
_SOURCES = {
    'y_m': (STATE, 'y_m'), 'v_mps': (STATE, 'v_mps'), 'a_mps2': (STATE, 'a_mps2'),
    'p1_pa': (STATE, 'p1_pa'), 'p2_pa': (STATE, 'p2_pa'), 'xv_a': (STATE, 'xv_a'),
    'u_unsat_v': (CONTROLLER_STATUS, 'u_unsat_v'), 'z1_m': (CONTROLLER_STATUS, 'z1_m'),
    'z2_mps': (CONTROLLER_STATUS, 'z2_mps'), 'z3_n': (CONTROLLER_STATUS, 'z3_n'),
    'theta_hat': (CONTROLLER_STATUS, 'theta_hat'),
    'leak_lpm_est': (CONTROLLER_STATUS, 'leak_lpm_est'),
    'ftc_active': (CONTROLLER_STATUS, 'ftc_active'),
    'v3': (DETECTOR_STATUS, 'v3'), 'vr': (DETECTOR_STATUS, 'vr'),
    'i_m': (DETECTOR_STATUS, 'i_m'), 'residual': (DETECTOR_STATUS, 'residual'),
    'raw_violation': (DETECTOR_STATUS, 'raw_violation'),
    'q_leak_lpm': (PLANT_TRUTH, 'q_leak_lpm'), 'ct_true': (PLANT_TRUTH, 'ct_true'),
    'eta': (PLANT_TRUTH, 'eta'),
}


class BagContentError(ValueError):
    """The bag lacks a topic or field the analysis needs."""


@dataclass
class TopicRecord:
    """The per-sample messages of one topic, in log-time (arrival) order."""

    topic: str
    fields: tuple
    data: np.ndarray          # (n, len(fields)): one row per sample received
    log_ns: np.ndarray        # int64 (n,): log time of the message that carried the row
    publish_ns: np.ndarray    # int64 (n,)
    rows_per_message: np.ndarray = None  # int64 (messages,): rows of each message, in order
    batched: bool = False     # the topic came in the batched layout

    def __post_init__(self):
        if self.rows_per_message is None:
            self.rows_per_message = np.ones(len(self.data), dtype=np.int64)

    @property
    def message_log_ns(self):
        """Log time of each message (int64, arrival order)."""
        starts = np.cumsum(self.rows_per_message) - self.rows_per_message
        return self.log_ns[starts] if len(starts) else self.log_ns[:0]

    def column(self, name):
        """Column ``name`` (KeyError naming the fields if absent)."""
        try:
            return self.data[:, self.fields.index(name)]
        except ValueError:
            raise KeyError(f'{self.topic}: no field {name!r}; fields are '
                           f'{", ".join(self.fields)}') from None

    @property
    def samples(self):
        """Sample indices k (int64) in arrival order."""
        return np.rint(self.data[:, 0]).astype(np.int64) if len(self.data) else \
            np.zeros(0, np.int64)


@dataclass
class BagRun:
    """What :func:`load_run` returns: the trace and everything known about the run."""

    bag_dir: Path
    scenario: object
    params_path: Path | None
    trace: dict
    timing: dict
    records: dict
    flag_messages: list = field(default_factory=list)   # [(log_ns, bool)] of /hydro/fault_flag
    metadata: dict | None = None
    warnings: list = field(default_factory=list)

    @property
    def info(self):
        """scenario_info (what compute_metrics needs) of the run."""
        return scenario_info(self.scenario)

    def metrics(self):
        """:func:`hydro_ftc.metrics.compute_metrics` of the trace (the simulator's keys)."""
        m = compute_metrics(self.trace, self.info)
        m['scenario'] = self.scenario.name
        m['controller'] = self.scenario.design.controller
        return m


# --- parameters ---------------------------------------------------------------------------

def find_params(bag_dir):
    """``params.yaml`` beside the bag (``DIR/params.yaml`` for ``DIR/bag``) or inside it."""
    bag_dir = Path(bag_dir)
    for cand in (bag_dir.parent / PARAMS_FILE, bag_dir / PARAMS_FILE):
        if cand.is_file():
            return cand
    return None


def load_bag_scenario(bag_dir, params_path=None):
    """(scenario, params path or None, warnings) of the run recorded in ``bag_dir``."""
    params_path = Path(params_path) if params_path else find_params(bag_dir)
    notes = []
    if params_path is None:
        notes.append(f'no {PARAMS_FILE} next to or in {bag_dir}: using the defaults '
                     f'(trajectory, period and fault parameters may be wrong)')
        scenario = load_scenario()
    else:
        scenario = load_scenario(params_path)
    run_name = Path(bag_dir).resolve()
    run_name = run_name.parent.name if run_name.name == 'bag' else run_name.name
    from dataclasses import replace
    scenario = replace(scenario, name=run_name)
    return scenario, params_path, notes


# --- reading ------------------------------------------------------------------------------

def read_records(bag_dir, topics=REQUIRED_TOPICS + OPTIONAL_TOPICS):
    """``{topic: TopicRecord}`` of the per-sample Float64MultiArray topics present in the bag.

    Each message is read with :func:`hydro_ftc.ros.messages.rows`: 1-row or batched layout,
    field names from the message's own label (self-describing layout), else (a message
    without any ``dim``) from :mod:`hydro_ftc.topics`. Every row of a batch gets its message's
    log and publish time.
    """
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray

    from ..ros.messages import LayoutError, parse_layout

    rows, logs, pubs, fields, per_msg, batched = {}, {}, {}, {}, {}, {}
    for m in read_messages(bag_dir, topics=list(topics)):
        msg = deserialize_message(m.data, Float64MultiArray)
        try:
            got, n_rows = parse_layout(msg, None if msg.layout.dim else
                                       DEFAULT_FIELDS.get(m.topic))
        except LayoutError as exc:
            raise BagContentError(f'{m.topic}: {exc}') from None
        if m.topic not in fields:
            fields[m.topic] = got
            rows[m.topic], logs[m.topic], pubs[m.topic], per_msg[m.topic] = [], [], [], []
            batched[m.topic] = False
        elif got != fields[m.topic]:
            raise BagContentError(f'{m.topic}: message with fields {",".join(got)}, the '
                                  f'first had {",".join(fields[m.topic])}')
        batched[m.topic] |= len(msg.layout.dim) == 2
        rows[m.topic].append(np.asarray(msg.data, dtype=float).reshape(n_rows, len(got)))
        logs[m.topic].append(np.full(n_rows, m.log_time_ns, dtype=np.int64))
        pubs[m.topic].append(np.full(n_rows, m.publish_time_ns, dtype=np.int64))
        per_msg[m.topic].append(n_rows)
    return {t: TopicRecord(t, fields[t], np.vstack(rows[t]), np.concatenate(logs[t]),
                           np.concatenate(pubs[t]), np.asarray(per_msg[t], dtype=np.int64),
                           batched[t]) for t in rows}


def read_flag_messages(bag_dir):
    """[(log_ns, bool)] of ``/hydro/fault_flag`` (std_msgs/Bool), in log-time order."""
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Bool
    return [(m.log_time_ns, bool(deserialize_message(m.data, Bool).data))
            for m in read_messages(bag_dir, topics=[FAULT_FLAG])]


# --- timing -------------------------------------------------------------------------------

def _stats(values_s):
    v = np.asarray(values_s, dtype=float)
    if not len(v):
        return {'count': 0, 'median_s': None, 'p99_s': None, 'max_s': None, 'min_s': None}
    return {'count': int(len(v)), 'median_s': float(np.median(v)),
            'p99_s': float(np.percentile(v, 99.0)), 'max_s': float(np.max(v)),
            'min_s': float(np.min(v))}


def _first_index(samples):
    """{sample: position of its first occurrence}."""
    first = {}
    for pos, k in enumerate(samples.tolist()):
        first.setdefault(k, pos)
    return first


def topic_timing(rec, n_expected, period_s):
    """Timing statistics of one topic (see the module docstring)."""
    samples = rec.samples
    running_max = np.maximum.accumulate(samples) if len(samples) else samples
    out_of_order = int(np.count_nonzero(samples[1:] < running_max[:-1])) if len(samples) else 0
    unique = np.unique(samples)
    expected = np.arange(n_expected, dtype=np.int64) if n_expected else unique
    missing = np.setdiff1d(expected, unique)
    # periods between messages; a message of r rows is expected r T after the previous one
    periods = np.diff(rec.message_log_ns) * 1e-9
    expected_period = rec.rows_per_message[1:] * period_s
    t_s = rec.column('t_s') if 't_s' in rec.fields else None
    stamp_err = (float(np.max(np.abs(t_s - samples * period_s))) if t_s is not None and len(t_s)
                 else None)
    return {
        'messages': int(len(rec.rows_per_message)),
        'rows': int(len(samples)),
        'batched': bool(rec.batched),
        'unique_samples': int(len(unique)),
        'duplicates': int(len(samples) - len(unique)),
        'out_of_order': out_of_order,
        'missing': int(len(missing)),
        'missing_first': [int(k) for k in missing[:MAX_LISTED_GAPS]],
        'extra_samples': int(np.count_nonzero(unique >= n_expected)) if n_expected else 0,
        'log_period': _stats(periods),
        'log_jitter': {k: v for k, v in _stats(np.abs(periods - expected_period)).items()
                       if k != 'min_s'},
        'max_stamp_error_s': stamp_err,
    }


def latency(rec_from, rec_to):
    """log_time(rec_to, k) - log_time(rec_from, k) over the samples k in both (s)."""
    a, b = _first_index(rec_from.samples), _first_index(rec_to.samples)
    common = sorted(set(a) & set(b))
    if not common:
        return _stats([])
    la = rec_from.log_ns[[a[k] for k in common]]
    lb = rec_to.log_ns[[b[k] for k in common]]
    st = _stats((lb - la) * 1e-9)
    st['negative'] = int(np.count_nonzero(lb < la))
    return st


def timing_stats(records, scenario, metadata=None):
    """The ``timing`` section of an analysis (plain dict, JSON-ready)."""
    n = scenario.n_samples
    T = scenario.sim.control_period_s
    out = {'period_s': T, 'expected_samples': n, 'topics': {}, 'latency_from_state': {}}
    if metadata:
        custom = metadata.get('custom_data') or {}
        if 'use_sim_time' in custom:
            out['log_clock'] = 'sim' if str(custom['use_sim_time']).lower() == 'true' \
                else 'system'
            if out['log_clock'] == 'sim':
                out['note'] = ('log times are the recorder\'s simulated /clock time: periods, '
                               'jitter and latencies are in simulated time (a lockstep run '
                               'advances /clock per sample), not wall-clock timing')
    for topic, rec in records.items():
        out['topics'][topic] = topic_timing(rec, n, T)
    if STATE in records:
        for topic in (COMMAND, CONTROLLER_STATUS, DETECTOR_STATUS):
            if topic in records and not records[topic].batched:
                out['latency_from_state'][topic] = latency(records[STATE], records[topic])
    cmd = out['latency_from_state'].get(COMMAND)
    if cmd:
        out['state_to_command_latency'] = cmd
    return out


# --- trace --------------------------------------------------------------------------------

def _aligned(rec, samples):
    """Rows of ``rec`` for ``samples`` (first copy), NaN rows where a sample is missing."""
    first = _first_index(rec.samples)
    out = np.full((len(samples), len(rec.fields)), np.nan)
    have = [i for i, k in enumerate(samples) if k in first]
    out[have] = rec.data[[first[samples[i]] for i in have]]
    return out


def trace_from_records(records, scenario):
    """The trace (dict of numpy arrays, :data:`TRACE_FIELDS`) from :func:`read_records`."""
    for topic in REQUIRED_TOPICS:
        if topic not in records:
            raise BagContentError(f'the bag has no {topic} messages (needed for the trace)')
    sets = [set(_first_index(records[t].samples)) for t in REQUIRED_TOPICS]
    samples = sorted(set.intersection(*sets))
    if not samples:
        raise BagContentError('no sample index is present in all of '
                              + ', '.join(REQUIRED_TOPICS))
    n = len(samples)
    cols = {}
    for topic, rec in records.items():
        rows = _aligned(rec, samples)
        cols[topic] = {name: rows[:, i] for i, name in enumerate(rec.fields)}
    trace = {'sample': np.asarray(samples, dtype=float), 't_s': cols[STATE]['t_s']}
    for name, (topic, fname) in _SOURCES.items():
        if topic in cols:
            if fname not in cols[topic]:
                raise BagContentError(f'{topic}: no field {fname!r}')
            trace[name] = cols[topic][fname]
        else:
            trace[name] = np.full(n, np.nan)
    # u_v is the command u_k; the truth's u_applied_v at k is the u held over [t_k-1, t_k),
    # so it is not a substitute sample for sample.
    trace['u_v'] = cols[COMMAND]['u_v'] if COMMAND in cols else np.full(n, np.nan)
    traj = make_trajectory(scenario.trajectory)
    trace['y_ref_m'] = np.array([traj(t)[0] for t in trace['t_s']])
    trace['fault_leak_lpm'] = _fault_leak(trace, scenario) if PLANT_TRUTH in cols \
        else np.full(n, np.nan)
    return {name: np.asarray(trace[name], dtype=float) for name in TRACE_FIELDS}


def _fault_leak(trace, scenario):
    """Fault part of the leakage (L/min) by :func:`hydro_ftc.simulator.plant_truth`."""
    plant = Plant(scenario.plant, scenario.fault)
    out = np.empty(len(trace['t_s']))
    cols = [trace[k] for k in ('t_s', 'y_m', 'v_mps', 'p1_pa', 'p2_pa', 'xv_a')]
    for i, (t, y, v, p1, p2, xv) in enumerate(zip(*cols)):
        plant.t_s = float(t)
        plant.x = (float(y), float(v), float(p1), float(p2), float(xv), 0.0)
        out[i] = plant_truth(plant)[1]
    return out


def load_run(bag_dir, params_path=None):
    """Read a bag (and its params.yaml): trace, timing, flag messages -> :class:`BagRun`."""
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise FileNotFoundError(f'bag directory {bag_dir} does not exist')
    scenario, params_path, notes = load_bag_scenario(bag_dir, params_path)
    for note in notes:
        _warnings.warn(note, stacklevel=2)
    records = read_records(bag_dir)
    trace = trace_from_records(records, scenario)
    try:
        metadata = read_metadata_file(str(bag_dir))
    except Exception as exc:  # noqa: BLE001 - metadata is optional for the analysis
        metadata = None
        notes.append(f'metadata.yaml unreadable: {exc}')
    timing = timing_stats(records, scenario, metadata)
    for topic in REQUIRED_TOPICS + OPTIONAL_TOPICS:
        if topic not in records:
            notes.append(f'topic {topic} not in the bag')
    return BagRun(bag_dir, scenario, params_path, trace, timing, records,
                  read_flag_messages(bag_dir), metadata, notes)
