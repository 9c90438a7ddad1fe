"""Rebuild a run's trace, metrics and loop timing from a bag in one streaming pass (no ROS).

The bag is read once with :func:`hydro_ftc.bag.reader.read_messages` and decoded with
:mod:`hydro_ftc.bag.cdr` (never rclpy). Sources, joined by the sample index k (every row starts
with ``sample``, ``t_s``): :data:`hydro_ftc.core.topics.TRACE_SOURCES` says which record type
(topic)
and field each trace field comes from - no field list here. ``/hydro/state``,
``/hydro/controller_status`` and ``/hydro/detector_status`` are required. The rows are the
samples with a state and a detector status (:data:`ROW_TOPICS`: what the detector decided
on); ``/hydro/controller_status``, ``/hydro/command`` and ``/hydro/plant_truth`` fill their
fields where they have the sample and are NaN where not - counted as missing samples of that
topic, never as non-finite values. A sample without a controller status (a stalled
controller, the plant in fail-safe) keeps its tracking error: z1 = y - x_1d is rebuilt from
the state and the run's reference (eq. 24), so the z1 metrics cover the episode (a warning
says how many). Without ``/hydro/plant_truth`` the
truth metrics are None and a warning says so. The fault's onset,
C_t, eta and leak flows come only from ``/hydro/plant_truth`` (the plant records the truth it
applied, a live injection included); nothing is re-simulated.

Parameters (:func:`bag_run_parameters`): the nodes publish theirs on ``/hydro/run_config``
(:mod:`hydro_ftc.core.run_config`), so a bag carries them whoever recorded it (``hydro-ftc
run``, the launch file, ``ros2 bag record``); they win over a ``params.yaml`` beside the bag
(a disagreement is warned), ``--params`` wins over both, and with neither the defaults are
used with a warning. A graph that ran until stopped (``continuous: true``, the launch file's
and ``ros2 run``'s default) is expected to have the samples up to its last recorded state,
not ``sim.duration_s``.

Streaming and memory: rows are decoded in blocks (one numpy prefix check for the many
messages of a fixed layout, :func:`hydro_ftc.bag.cdr.decode_rows_bulk`; the rest one by one),
joined in sample order once every required topic has passed a sample (a margin of
:data:`JOIN_MARGIN` samples absorbs batching and reordering), and fed as chunks to
:class:`hydro_ftc.core.metrics.MetricsAccumulator`, to a
:class:`hydro_ftc.analysis.plots.Decimator` (the
min/max envelope the figures are drawn from) and to an optional ``on_chunk`` callback (the
detector replay). Per topic only a bitmap of the samples seen (1 byte per sample) and
histograms of periods and latencies (1 us bins) grow with the run. ``keep_trace=True`` keeps
the whole joined trace (tests, short runs).

The run (:func:`recorded_run`, issue 27): a bag may hold messages of other runs - a bag
played back, a leftover tool's latched forgeries. The run analysed is the one named in
``run.json`` beside the bag (``hydro-ftc run``), else the one whose plant announced it the most
(:func:`hydro_ftc.core.traffic.choose_run` over the recorded run statuses); a warning names
every other run id found, and without any run status the bag is analysed whole, as before run
ids (a note says so if it holds latched messages naming a run). Only that run's messages are
used: per-sample messages whose ``data_offset`` is not its token (:mod:`hydro_ftc.core.traffic`)
are left out and counted (``timing.topics[T].foreign_messages`` and a warning), and so are
``/hydro/run_config`` and ``/hydro/fault_class`` messages of another ``run_id`` or none (in a bag
whose run's messages carry one); the recorded ``/hydro/fault_flag`` (std_msgs/Bool: no run id)
keeps only the transitions the run's own detector statuses have (``i_m``), the others are
counted in a warning.

Robustness: a message that cannot be decoded (bad CDR), has another layout, a field label
other than the topic's, or an invalid sample index is skipped and counted per topic and
reason (``timing.topics[T].bad_messages`` and a warning); NaN/inf values are counted per topic
and left out of every metric (warning); missing sample indices (gaps) per topic are counted
(``missing``, the first ones listed) and warned.

Timing (per topic): message and row counts, batched or not, duplicates, out-of-order
arrivals (a sample index lower than one already received, in log-time order), missing sample
indices against 0 .. n-1 of the run, period of the message log times (median/p99/max/min) and
its jitter |period - r T| for a message of r rows; latency from the state of sample k to the
command, controller and detector messages of the same k (1-row topics only: a batch is
published with its last row). Quantiles are read from 1 us histograms (clamped to the exact
min and max).
"""
from __future__ import annotations

import json
import warnings as _warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..bag import BagNoteWarning, cdr
from ..core.loader import load_json
from ..bag.metadata import PARAMS_FILE, BagFormatError, find_params_file, read_metadata_file
from ..bag.reader import read_messages
from ..core.metrics import MetricsAccumulator
from ..core.params import ParameterError, Scenario, load_scenario, with_overrides
from ..core.run_config import RunConfigError, decode_run_config, merge_configs, \
    run_config_run_id
from ..core.topics import (COMMAND, CONTROLLER_STATUS, DETECTOR_STATUS, FAULT_CLASS, FAULT_FLAG,
                           KEY_FIELDS, PLANT_TRUTH, RECORD_BY_TOPIC, RUN_CONFIG, RUN_STATUS,
                           STATE, TRACE_FIELDS, TRACE_SOURCES)
from ..core.traffic import choose_run, run_token
from ..core.engine import reference_positions
from .life_cycle import LifeCycle

REQUIRED_TOPICS = (STATE, CONTROLLER_STATUS, DETECTOR_STATUS)
ROW_TOPICS = (STATE, DETECTOR_STATUS)
"""The rows of the analysis and of the detector replay (``load_run``'s default): every sample
with a recorded state and a recorded detector status - the states the detector node processed
(it publishes a status for each, and only for those). A sample the controller did not compute
(stalled, or the plant in fail-safe) is a row too: its controller fields are NaN but its
tracking error is rebuilt from the state (:class:`_Join`), so the z1 metrics and figures
include the episode."""
OPTIONAL_TOPICS = (COMMAND, PLANT_TRUTH)
MAX_LISTED_GAPS = 20
MAX_LISTED_TRANSITIONS = 1000
BLOCK = 20_000          # messages of one topic decoded together
JOIN_MARGIN = 2_000     # samples a topic may lag behind the others before rows are joined
MAX_PENDING = 500_000   # rows of one topic waiting for the others before a forced join
HIST_RES_NS = 1_000


class BagContentError(ValueError):
    """The bag lacks a topic or field the analysis needs, or cannot be read."""


# --- streaming statistics -----------------------------------------------------------------

class Quantiles:
    """Count, min, max exactly and quantiles from a histogram of 1 us bins (ns values)."""

    def __init__(self) -> None:
        self.hist: dict[int, int] = {}
        self.count = 0
        self.min: Any = None  # int (ns) once a value was added
        self.max: Any = None

    def add(self, ns: Any) -> None:
        ns = np.asarray(ns, dtype=np.int64)
        if not len(ns):
            return
        self.count += len(ns)
        lo, hi = int(ns.min()), int(ns.max())
        self.min = lo if self.min is None else min(self.min, lo)
        self.max = hi if self.max is None else max(self.max, hi)
        keys, counts = np.unique(ns // HIST_RES_NS, return_counts=True)
        h = self.hist
        for k, c in zip(keys.tolist(), counts.tolist()):
            h[k] = h.get(k, 0) + c

    def quantile(self, q: float) -> int | None:
        if not self.count:
            return None
        rank = q * (self.count - 1)
        seen = 0
        for k in sorted(self.hist):
            seen += self.hist[k]
            if seen > rank:
                return min(max(k * HIST_RES_NS, self.min), self.max)
        return self.max

    def stats(self, with_min: bool = True) -> dict[str, Any]:
        """{count, median_s, p99_s, max_s[, min_s]} (None values when empty)."""
        s = 1e-9
        median, p99 = self.quantile(0.5), self.quantile(0.99)  # None when empty
        out = {'count': int(self.count),
               'median_s': None if median is None else median * s,
               'p99_s': None if p99 is None else p99 * s,
               'max_s': None if self.max is None else self.max * s}
        if with_min:
            out['min_s'] = None if self.min is None else self.min * s
        return out


class _Topic:
    """Decoding state and timing statistics of one per-sample topic."""

    def __init__(self, topic: str, period_ns: int) -> None:
        self.topic = topic
        self.period_ns = period_ns
        self.fields: Any = None  # the field labels (a tuple) once a message decoded
        self.payloads, self.logs = [], []
        self.messages = 0
        self.rows = 0
        self.batched = False
        self.seen = np.zeros(1 << 16, dtype=bool)
        self.duplicates = 0
        self.out_of_order = 0
        self.running_max = -1
        self.last_log: int | None = None
        self.period = Quantiles()
        self.jitter = Quantiles()
        self.stamp_err: float | None = None
        self.bad = {}
        self.nonfinite = 0
        self.nonfinite_rows = 0
        self.token: int | None = None  # the run's token (core.traffic.run_token), by _stream
        self.foreign = 0  # messages with another token, left out
        self.first_log: int | None = None
        # rows waiting for the join: lists of (samples, data, log_ns)
        self.pending = []
        self.pending_rows = 0
        self.max_sample = -1

    def count_bad(self, reason: str) -> None:
        self.bad[reason] = self.bad.get(reason, 0) + 1

    def process(self) -> None:
        """Decode the buffered messages, update the statistics, queue the rows for the join."""
        payloads, logs = self.payloads, self.logs
        self.payloads, self.logs = [], []
        i0 = self._learn_fields(payloads)
        payloads, logs = payloads[i0:], logs[i0:]
        if not payloads:
            return
        decoded = self._decode(payloads, logs)
        if decoded is None:
            return
        data, per_msg, msg_logs = decoded
        data, row_logs = self._keep_valid_samples(data, np.repeat(msg_logs, per_msg))
        self._time_messages(per_msg, msg_logs)
        self._account_rows(data, row_logs)

    def _learn_fields(self, payloads: list) -> int:
        """Take the field labels from the first decodable message (until known); the index of
        the first message after the ones skipped as bad on the way."""
        i0 = 0
        while self.fields is None and i0 < len(payloads):
            try:
                self.fields = tuple(cdr.decode_rows(payloads[i0])[0])
                if self.fields[:2] != KEY_FIELDS:
                    raise cdr.LayoutError(f'fields {",".join(self.fields)} do not start with '
                                          f'{",".join(KEY_FIELDS)}')
            except cdr.CdrError as exc:
                self.fields = None
                self.messages += 1
                self.count_bad(_reason(exc))
                i0 += 1
        return i0

    def _decode(self, payloads: list, logs: list
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(rows, rows per message, log time per message) of the messages that decode with
        this topic's fields (bulk where the layout is fixed, one by one otherwise; the rest
        counted as bad); None if none does."""
        assert self.fields is not None
        nf = len(self.fields)
        values, ok, tokens = cdr.decode_rows_bulk(payloads, self.fields, tokens=True)
        own = self.token
        if own is not None:  # another run's messages (a stray publisher recorded) left out
            foreign = ok & (tokens != own)
            if foreign.any():
                self.foreign += int(np.count_nonzero(foreign))
                self.messages += int(np.count_nonzero(foreign))
                keep = ~foreign
                payloads = [p for p, k in zip(payloads, keep) if k]
                logs = [lg for lg, k in zip(logs, keep) if k]
                values, ok = values[keep], ok[keep]
        blocks, per_msg, msg_logs = [], [], []
        for i, p in enumerate(payloads):
            self.messages += 1
            if ok[i]:
                blocks.append(values[i:i + 1])
                per_msg.append(1)
                msg_logs.append(logs[i])
                continue
            try:
                msg = cdr.decode_float64_multi_array(p)
                got, n_rows = cdr.parse_layout(msg)
                rows = msg.data.reshape(n_rows, len(got))
            except cdr.CdrError as exc:
                self.count_bad(_reason(exc))
                continue
            if own is not None and msg.layout.data_offset != own:
                self.foreign += 1
                continue
            if tuple(got) != self.fields:
                self.count_bad('wrong field label')
                continue
            if len(rows) != 1:
                self.batched = True
            blocks.append(rows)
            per_msg.append(len(rows))
            msg_logs.append(logs[i])
        if not blocks:
            return None
        if len(blocks) == len(payloads) and all(n == 1 for n in per_msg):
            data = values
        else:
            data = np.concatenate(blocks).reshape(-1, nf)
        return (data, np.asarray(per_msg, dtype=np.int64),
                np.asarray(msg_logs, dtype=np.int64))

    def _keep_valid_samples(self, data: np.ndarray, row_logs: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
        """Drop the rows with an invalid sample index (counted), count non-finite values."""
        sample_f = data[:, 0]
        good = np.isfinite(sample_f) & (sample_f >= 0) & (sample_f == np.rint(sample_f))
        if not good.all():
            self.bad['bad sample index'] = self.bad.get('bad sample index', 0) + int(
                np.count_nonzero(~good))
            data, row_logs = data[good], row_logs[good]
        fin = np.isfinite(data)
        if not fin.all():
            self.nonfinite += int(np.count_nonzero(~fin))
            self.nonfinite_rows += int(np.count_nonzero(~fin.all(axis=1)))
        return data, row_logs

    def _time_messages(self, per_msg: np.ndarray, msg_logs: np.ndarray) -> None:
        """Periods and jitter of the message log times (arrival order)."""
        if self.first_log is None:
            self.first_log = int(msg_logs[0])
        prev = [] if self.last_log is None else [self.last_log]
        all_logs = np.concatenate([np.asarray(prev, dtype=np.int64), msg_logs])
        periods = np.diff(all_logs)
        rows_next = per_msg if prev else per_msg[1:]
        self.period.add(periods)
        self.jitter.add(np.abs(periods - rows_next * self.period_ns))
        self.last_log = int(msg_logs[-1])

    def _account_rows(self, data: np.ndarray, row_logs: np.ndarray) -> None:
        """Rows: samples seen, duplicates, order, stamp errors; queue them for the join."""
        samples = data[:, 0].astype(np.int64)
        self.rows += len(samples)
        if not len(samples):
            return
        run = np.maximum.accumulate(np.concatenate([[self.running_max], samples]))
        self.out_of_order += int(np.count_nonzero(samples < run[:-1]))
        self.running_max = int(run[-1])
        top = int(samples.max())
        if top >= len(self.seen):
            grown = np.zeros(max(top + 1, 2 * len(self.seen)), dtype=bool)
            grown[:len(self.seen)] = self.seen
            self.seen = grown
        uniq = np.unique(samples)
        self.duplicates += len(samples) - len(uniq) + int(np.count_nonzero(self.seen[uniq]))
        self.seen[uniq] = True
        t_s = data[:, 1]
        err = np.abs(t_s - samples * (self.period_ns * 1e-9))
        err = err[np.isfinite(err)]
        if len(err):
            e = float(err.max())
            self.stamp_err = e if self.stamp_err is None else max(self.stamp_err, e)
        self.pending.append((samples, data, row_logs))
        self.pending_rows += len(samples)
        self.max_sample = max(self.max_sample, top)

    def take(self, wm: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(unique samples <= wm sorted, their rows (first copy), their log times)."""
        if not self.pending:
            return np.zeros(0, np.int64), np.zeros((0, len(self.fields or ()))), \
                np.zeros(0, np.int64)
        s = np.concatenate([p[0] for p in self.pending])
        d = np.concatenate([p[1] for p in self.pending])
        lg = np.concatenate([p[2] for p in self.pending])
        sel = s <= wm
        rest = ~sel
        self.pending = [(s[rest], d[rest], lg[rest])] if rest.any() else []
        self.pending_rows = int(np.count_nonzero(rest))
        s, d, lg = s[sel], d[sel], lg[sel]
        uniq, first = np.unique(s, return_index=True)
        return uniq, d[first], lg[first]

    def timing(self, n_expected: int | None) -> dict[str, Any]:
        seen = self.seen[:n_expected] if n_expected else self.seen
        unique = int(np.count_nonzero(self.seen))
        missing_idx = np.flatnonzero(~seen) if n_expected else np.zeros(0, np.int64)
        if n_expected and len(seen) < n_expected:
            missing_idx = np.concatenate([missing_idx, np.arange(len(seen), n_expected)])
        return {
            'messages': int(self.messages),
            'rows': int(self.rows),
            'batched': bool(self.batched),
            'unique_samples': unique,
            'duplicates': int(self.duplicates),
            'out_of_order': int(self.out_of_order),
            'missing': int(len(missing_idx)),
            'missing_first': [int(k) for k in missing_idx[:MAX_LISTED_GAPS]],
            'extra_samples': int(np.count_nonzero(self.seen[n_expected:])) if n_expected
            else 0,
            'log_period': self.period.stats(),
            'log_jitter': self.jitter.stats(with_min=False),
            'max_stamp_error_s': self.stamp_err,
            'bad_messages': dict(self.bad),
            'nonfinite_values': int(self.nonfinite),
            'nonfinite_rows': int(self.nonfinite_rows),
            'foreign_messages': int(self.foreign),
        }


def _reason(exc: BaseException) -> str:
    return 'wrong layout' if isinstance(exc, cdr.LayoutError) else 'bad CDR'


# --- the run --------------------------------------------------------------------------------

@dataclass
class BagRun:
    """What :func:`load_run` returns: metrics, timing, decimated trace and what was noticed."""

    bag_dir: Path
    scenario: Scenario
    params_path: Path | None
    core_metrics: dict
    timing: dict
    plot_trace: dict | None
    trace: dict | None = None
    flag_transitions: list = field(default_factory=list)
    metadata: dict | None = None
    warnings: list = field(default_factory=list)
    onset_s: float | None = None
    has_truth: bool = False
    params_from_bag: list = field(default_factory=list)
    """Nodes whose ``/hydro/run_config`` in the bag gave the parameters (empty: none)."""
    run_id: str | None = None
    """The run analysed (:func:`recorded_run`; None: a bag without run ids)."""
    fault_classes: list = field(default_factory=list)
    """The run's recorded ``/hydro/fault_class`` decisions (decoded JSON objects)."""
    partial: str | None = None
    """The sentence saying the run is partial (:func:`partial_run`), None for a whole run."""
    life_cycle: dict = field(default_factory=dict)
    """Repairs and acknowledgements found
    (:meth:`hydro_ftc.analysis.life_cycle.LifeCycle.result`)."""

    def metrics(self) -> dict[str, Any]:
        """:func:`hydro_ftc.core.metrics.compute_metrics` keys of the run, + scenario,
        controller."""
        m = dict(self.core_metrics)
        m['scenario'] = self.scenario.name
        m['controller'] = self.scenario.design.controller
        return m


def _is_bag_dir(path: Path) -> bool:
    return path.is_dir() and ((path / 'metadata.yaml').is_file()
                              or any(path.glob('*.mcap')))


def resolve_bag(path: str | Path) -> Path:
    """The bag directory ``path`` means: a bag directory itself; a run directory holding
    ``bag/`` (``hydro-ftc run --out DIR``); an ``.mcap`` file that is its directory's only
    bag file. Anything else is a FileNotFoundError saying what to pass instead."""
    path = Path(path)
    if _is_bag_dir(path):
        return path
    if path.is_dir():
        if _is_bag_dir(path / 'bag'):
            return path / 'bag'
        found = sorted(str(d.parent) for d in path.glob('*/metadata.yaml'))
        raise FileNotFoundError(
            f'{path} holds no bag (no metadata.yaml or .mcap in it, no bag/ below it); pass a '
            f'bag directory' + (f', e.g. {", ".join(found[:5])}' if found else ''))
    if path.is_file() and path.suffix == '.mcap':
        parent = path.parent
        try:
            info = read_metadata_file(str(parent))
        except (OSError, ValueError):
            info = None
        names = info['relative_file_paths'] if info else sorted(
            p.name for p in parent.glob('*.mcap'))
        if names == [path.name]:
            return parent
        raise FileNotFoundError(
            f'{path} is one of several bag files in {parent}; pass a bag directory: e.g. '
            f'mkdir B && cp {path} B/ && hydro-ftc bag repair B && hydro-ftc analyze B')
    if path.is_file():
        raise FileNotFoundError(f'{path} is a file, not a bag; pass the bag directory '
                                f'(rosbag2: metadata.yaml + .mcap) or its .mcap file')
    raise FileNotFoundError(f'bag directory {path} does not exist')


def find_params(bag_dir: str | Path) -> Path | None:
    """``params.yaml`` beside the bag (``DIR/params.yaml`` for ``DIR/bag``) or inside it."""
    found = find_params_file(bag_dir)
    return Path(found) if found else None


@dataclass
class RunParameters:
    """The parameters of the run recorded in a bag, and where they came from."""

    scenario: Scenario
    params_path: Path | None
    notes: list
    from_bag: list = field(default_factory=list)
    """Nodes whose ``/hydro/run_config`` message gave parameters (empty: none in the bag)."""
    continuous: bool = False
    """The graph ran until stopped (``continuous: true``): its length is what was recorded."""


def _bag_error(bag_dir: Any, exc: BaseException) -> BagContentError:
    """BagContentError of a damaged/hostile bag (the bag layer's message, file named)."""
    if isinstance(exc, BagFormatError):
        return BagContentError(str(exc))
    return BagContentError(f'{bag_dir}: unreadable bag ({type(exc).__name__}: {exc})')


def read_metadata(bag_dir: str | Path) -> dict | None:
    """The bag's validated metadata dict (None without metadata.yaml); BagContentError if it
    is malformed or names files outside the bag."""
    try:
        return read_metadata_file(str(bag_dir))
    except (OSError, ValueError) as exc:
        raise _bag_error(bag_dir, exc) from None


@dataclass
class RecordedRun:
    """The run a bag is analysed as (:func:`recorded_run`) and its latched messages."""

    run_id: str | None
    run_configs: list
    """``[(node, parameters)]`` of the run's ``/hydro/run_config`` messages, in log order."""
    fault_classes: list
    """The run's ``/hydro/fault_class`` messages (decoded JSON objects), in log order."""
    notes: list


def _run_json_id(bag_dir: Path) -> str | None:
    """``run_id`` of the ``run.json`` of ``hydro-ftc run`` beside ``DIR/bag`` (None if none)."""
    resolved = bag_dir.resolve()
    if resolved.name != 'bag':
        return None
    try:
        doc = load_json(resolved.parent / 'run.json', 'run record', limit=4 << 20)
    except (OSError, ValueError):
        return None
    run_id = doc.get('run_id') if isinstance(doc, dict) else None
    return run_id if isinstance(run_id, str) and run_id else None


def _keep_run(kind: str, items: list, run_id: str | None, notes: list) -> list:
    """Of ``items`` ``[(run id or None, value)]`` the values of ``run_id``'s; the rest are
    counted in a note - unless no item names a run (a bag recorded before run ids: all kept)."""
    if not any(r is not None for r, _ in items):
        return [v for _, v in items]
    kept = [v for r, v in items if r == run_id]
    left = len(items) - len(kept)
    if left:
        notes.append(f'{kind}: {left} message(s) of another run or publisher (run id not '
                     f'{str(run_id)[:8]}) left out')
    return kept


def recorded_run(bag_dir: str | Path, metadata: dict | None = None) -> RecordedRun:
    """The run the bag is of and its latched messages, from one pass over the bag's run
    statuses, run configs and fault classes (small topics; see the module docstring)."""
    bag_dir = Path(bag_dir)
    statuses: list[tuple[str, object]] = []
    configs: list[tuple[str | None, tuple[str, dict]]] = []
    classes: list[tuple[str | None, dict]] = []
    notes: list[str] = []
    bad = 0
    try:
        for m in read_messages(bag_dir, topics=[RUN_STATUS, RUN_CONFIG, FAULT_CLASS],
                               info=metadata):
            try:
                text = cdr.decode_string(m.data)
                if m.topic == RUN_CONFIG:
                    configs.append((run_config_run_id(text), decode_run_config(text)))
                    continue
                doc = json.loads(text)
            except (cdr.CdrError, RunConfigError, UnicodeDecodeError):
                bad += m.topic == RUN_CONFIG
                continue
            except (ValueError, RecursionError):
                continue
            if not isinstance(doc, dict):
                continue
            run_id = doc.get('run_id') if isinstance(doc.get('run_id'), str) else None
            if m.topic == RUN_STATUS:
                statuses.append((str(doc.get('state')), run_id))
            else:
                classes.append((run_id, doc))
    except (OSError, ValueError) as exc:
        raise _bag_error(bag_dir, exc) from None
    if bad:
        notes.append(f'{RUN_CONFIG}: skipped {bad} malformed message(s)')
    run_id, counts = choose_run(statuses)
    named = _run_json_id(bag_dir)
    if named is not None:
        run_id, why = named, 'named in run.json'
    else:
        why = 'the run its plant announced the most'
    others = [r for r in counts if r != run_id]
    if others:
        notes.append(f'the bag holds the run status of {len(others)} other run(s) '
                     f'({", ".join(f"{r[:8]}: {counts[r]} status(es)" for r in others[:5])}): '
                     f'analysing run {str(run_id)[:8]} ({why}); the other runs\' messages are '
                     'left out')
    if named is not None and named not in counts and counts:
        notes.append(f'{RUN_STATUS}: no status of run {named[:8]} (run.json) in the bag')
    if run_id is None and any(r is not None for r, _ in configs + classes):
        notes.append(f'no {RUN_STATUS} in the bag: its latched messages were not checked '
                     'against a run')
        return RecordedRun(None, [c for _, c in configs], [c for _, c in classes], notes)
    return RecordedRun(run_id, _keep_run(RUN_CONFIG, configs, run_id, notes),
                       _keep_run(FAULT_CLASS, classes, run_id, notes), notes)


def recorded_run_configs(bag_dir: str | Path, metadata: dict | None = None
                         ) -> tuple[list[tuple[str, dict]], list[str]]:
    """The run's decoded ``/hydro/run_config`` messages (:func:`recorded_run`), in log-time
    order, and notes."""
    run = recorded_run(bag_dir, metadata)
    return run.run_configs, run.notes


def bag_run_parameters(bag_dir: str | Path, params_path: str | Path | None = None,
                       metadata: dict | None = None, recorded: RecordedRun | None = None
                       ) -> RunParameters:
    """The :class:`RunParameters` of the run in ``bag_dir``.

    Sources, later ones winning: the defaults (``config/hydro_ftc.yaml``); ``params.yaml``
    beside or in the bag (:func:`find_params`); the parameters the nodes published on
    ``/hydro/run_config`` (:mod:`hydro_ftc.core.run_config`; the bag carries them whoever
    recorded it) - and an explicit ``params_path`` wins over all. A disagreement between
    ``params.yaml`` and the bag is noted; so is a run with neither.
    """
    bag_dir = Path(bag_dir)
    explicit = params_path is not None
    params_path = Path(params_path) if params_path is not None else find_params(bag_dir)
    notes = []
    scenario = load_scenario(params_path) if params_path is not None else load_scenario()
    recorded = recorded if recorded is not None else recorded_run(bag_dir, metadata)
    configs = recorded.run_configs
    notes += recorded.notes
    flat, graph, nodes, changes = merge_configs(configs)
    if flat and not explicit:
        base = scenario.flat()
        differ = sorted(k for k, v in flat.items() if k in base and base[k] != v)
        if params_path is not None and differ:
            notes.append(f'{params_path} differs from the parameters recorded in the bag '
                         f'({", ".join(differ[:5])}{" ..." if len(differ) > 5 else ""}): '
                         f'using the bag\'s')
        try:
            scenario = with_overrides(scenario, flat)
        except ParameterError as exc:
            notes.append(f'{RUN_CONFIG}: recorded parameters not usable ({exc}); using '
                         f'{params_path or "the defaults"}')
            nodes = []
    if changes:
        notes.append(f'parameters changed during the run ({"; ".join(changes[:5])}'
                     f'{" ..." if len(changes) > 5 else ""}): the values at the start are used')
    if params_path is None and not nodes:
        notes.append(f'no {PARAMS_FILE} next to or in {bag_dir} and no {RUN_CONFIG} in the '
                     f'bag: using the defaults (period and expected length may be wrong)')
    elif nodes and len(nodes) < 3 and params_path is None:
        notes.append(f'{RUN_CONFIG} of {", ".join(nodes)} only: the other groups are the '
                     f'defaults')
    resolved = bag_dir.resolve()
    run_name = resolved.parent.name if resolved.name == 'bag' else resolved.name
    continuous = bool(graph.get('continuous', False))
    return RunParameters(replace(scenario, name=run_name), params_path, notes, nodes,
                         continuous)


def load_bag_scenario(bag_dir: str | Path, params_path: str | Path | None = None
                      ) -> tuple[Scenario, Path | None, list[str]]:
    """(scenario, params path or None, warnings) of the run recorded in ``bag_dir``
    (:func:`resolve_bag`: also a run directory or an .mcap file)."""
    bag_dir = resolve_bag(bag_dir)
    rp = bag_run_parameters(bag_dir, params_path, read_metadata(bag_dir))
    return rp.scenario, rp.params_path, rp.notes


class _Join:
    """Joins the topics' rows by sample and hands chunks (trace dicts) to the consumers.

    Rows of an optional topic missing for a joined sample are NaN in the chunk; how many is
    counted per topic in :attr:`filled`, so that they are reported as missing samples, not
    as non-finite values.

    ``rows_of``: the topics whose samples make the rows (a row for every sample all of them
    have; default :data:`ROW_TOPICS`); the other topics' fields are NaN where they lack a
    row's sample. The default rows are the samples the detector node decided on, whether or
    not the controller computed them (a stalled controller, the plant's fail-safe): the
    tracking error of such a sample is the actuator's all the same, so ``z1_m`` and
    ``y_ref_m`` are rebuilt from the state and ``reference`` (x_1d(t), the scenario's
    trajectory): z1 = y - x_1d (24), :func:`hydro_ftc.core.controller.backstepping_errors`'
    first line (counted with the other missing controller rows in :attr:`filled`). Without
    ``reference`` they stay NaN.

    A row that reaches the join after its sample was joined (more than :data:`JOIN_MARGIN`
    samples behind the other topics in the bag's log order) is left out and counted per topic
    in :attr:`late` - the chunks stay in sample order.
    """

    def __init__(self, topics: dict[str, _Topic], consumers: list[Callable[[dict], None]],
                 rows_of: tuple[str, ...] = (),
                 reference: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        self.topics = topics
        self.consumers = consumers
        self.rows_of = rows_of or ROW_TOPICS
        self.reference = reference
        self.done_wm = -1
        self.latency = {t: Quantiles() for t in (COMMAND, CONTROLLER_STATUS, DETECTOR_STATUS)}
        self.latency_negative = {t: 0 for t in self.latency}
        self.checked = False
        self.rows = 0
        self.filled = {t: 0 for t in topics if t not in self.rows_of}
        self.late = {t: 0 for t in topics}

    def _check_fields(self) -> None:
        for rec, name in TRACE_SOURCES.values():
            tp = self.topics.get(rec.topic)
            if rec.topic in REQUIRED_TOPICS and tp is not None and tp.fields is not None \
                    and name not in tp.fields:
                raise BagContentError(f'{rec.topic}: no field {name!r}; its fields are '
                                      f'{",".join(tp.fields)}')
        self.checked = True

    def maybe_emit(self, final: bool = False) -> None:
        req = [self.topics[t] for t in REQUIRED_TOPICS]
        if final:
            wm = max(t.max_sample for t in self.topics.values())
        else:
            if any(t.fields is None for t in req):
                if max(t.pending_rows for t in self.topics.values()) < MAX_PENDING:
                    return
                wm = max(t.max_sample for t in self.topics.values()) - MAX_PENDING // 2
            else:
                wm = min(t.max_sample for t in req) - JOIN_MARGIN
                forced = max(t.max_sample for t in self.topics.values()) - MAX_PENDING
                wm = max(wm, forced)
        if wm <= self.done_wm:
            return
        self.emit(wm)

    def _latencies(self, taken: dict[str, tuple]) -> None:
        state = taken.get(STATE)
        if state is None:
            return
        for topic, q in self.latency.items():
            tp = self.topics.get(topic)
            if topic in taken and tp is not None and not tp.batched:
                _, ia, ib = np.intersect1d(state[0], taken[topic][0], assume_unique=True,
                                           return_indices=True)
                d = taken[topic][2][ib] - state[2][ia]
                q.add(d)
                self.latency_negative[topic] += int(np.count_nonzero(d < 0))

    def emit(self, wm: int) -> None:
        joined_up_to, self.done_wm = self.done_wm, wm
        taken = {name: tp.take(wm) for name, tp in self.topics.items() if tp.fields is not None}
        for name, (uniq, data, logs) in taken.items():
            late = uniq <= joined_up_to      # their sample was joined (or left out) already
            if late.any():
                self.late[name] += int(np.count_nonzero(late))
                taken[name] = (uniq[~late], data[~late], logs[~late])
        self._latencies(taken)
        if any(t not in taken for t in REQUIRED_TOPICS):
            return
        if not self.checked:
            self._check_fields()
        common = taken[self.rows_of[0]][0]
        for t in self.rows_of[1:]:
            common = np.intersect1d(common, taken[t][0], assume_unique=True)
        if not len(common):
            return
        chunk = {'sample': common.astype(float)}
        cols = {}
        no_status = None  # rows without a controller status (None: the status makes the rows)
        for name, (uniq, data, _) in taken.items():
            pos = np.searchsorted(uniq, common)
            pos = np.minimum(pos, max(len(uniq) - 1, 0))
            have = (uniq[pos] == common) if len(uniq) else np.zeros(len(common), bool)
            if name in self.rows_of:
                cols[name] = data[pos]
            else:
                rows = np.full((len(common), data.shape[1]), np.nan)
                rows[have] = data[pos[have]]
                cols[name] = rows
                self.filled[name] += int(np.count_nonzero(~have))
                if name == CONTROLLER_STATUS:
                    no_status = ~have
        chunk['t_s'] = cols[STATE][:, 1]
        for f, (rec, fname) in TRACE_SOURCES.items():
            tp = self.topics.get(rec.topic)
            if rec.topic in cols and tp is not None and fname in tp.fields:
                chunk[f] = cols[rec.topic][:, tp.fields.index(fname)]
        if no_status is not None and no_status.any():
            self._rebuild_tracking(chunk, no_status)
        self.rows += len(common)
        for consume in self.consumers:
            consume(chunk)


    def _rebuild_tracking(self, chunk: dict, rows: np.ndarray) -> None:
        """z1 = y - x_1d (24) and y_ref = x_1d of the ``rows`` without a controller status."""
        if self.reference is None or 'y_m' not in chunk:
            return
        x1d = self.reference(chunk['t_s'][rows])
        for name, value in (('z1_m', chunk['y_m'][rows] - x1d), ('y_ref_m', x1d)):
            if name in chunk:
                chunk[name][rows] = value


class _FlagLog:
    """The recorded ``/hydro/fault_flag`` transitions (log time ns, value), first ones kept."""

    def __init__(self) -> None:
        self.transitions: list[tuple[int, bool]] = []
        self.last: bool | None = None
        self.changes, self.bad, self.foreign = 0, 0, 0

    def add(self, data: bytes, log_ns: int) -> None:
        try:
            value = cdr.decode_bool(data)
        except cdr.CdrError:
            self.bad += 1
            return
        if value != self.last:
            self.changes += 1
            if len(self.transitions) < MAX_LISTED_TRANSITIONS:
                self.transitions.append((log_ns, value))
            self.last = value

    def keep_own(self, own: list[bool]) -> None:
        """Keep the recorded transitions that the run's own detector statuses have: ``own``
        is the sequence of I_m values of its changes (the first sample's included), in sample
        order - the detector publishes the flag at the first sample and on every change, so
        its flag is that sequence; a recorded transition that does not come next in it (a
        leftover tool's latched flag, another run's) is left out and counted."""
        kept, i, recorded = [], 0, len(self.transitions)
        for log_ns, value in self.transitions:
            if i < len(own) and own[i] == value:
                kept.append((log_ns, value))
                i += 1
            elif not kept or kept[-1][1] != value:
                self.foreign += 1
        self.transitions = kept
        self.changes -= recorded - len(kept)

    def notes(self) -> list[str]:
        out = []
        if self.foreign:
            out.append(f'{FAULT_FLAG}: {self.foreign} recorded transition(s) that the run\'s own '
                       f'{DETECTOR_STATUS} (i_m) does not have - another publisher\'s or run\'s '
                       'flag - left out')
        if self.bad:
            out.append(f'{FAULT_FLAG}: skipped {self.bad} malformed message(s)')
        if self.changes > len(self.transitions):
            out.append(f'{FAULT_FLAG}: {self.changes} transitions, first '
                       f'{MAX_LISTED_TRANSITIONS} listed')
        return out


def _stream(bag_dir: Path, metadata: dict | None, topics: dict[str, _Topic], join: _Join,
            flags: _FlagLog, notes: list[str]) -> None:
    """The one pass over the bag: topics' messages decoded in blocks and joined, the flag
    logged; a file read without its index (not closed) is noted in ``notes``. Damage is a
    BagContentError naming the file."""
    try:
        for m in read_messages(bag_dir, topics=list(topics) + [FAULT_FLAG],
                               info=metadata, notes=notes):
            tp = topics.get(m.topic)
            if tp is None:
                flags.add(m.data, m.log_time_ns)
                continue
            tp.payloads.append(m.data)
            tp.logs.append(m.log_time_ns)
            if len(tp.payloads) >= BLOCK:
                tp.process()
                if m.topic == STATE:
                    join.maybe_emit()
        for tp in topics.values():
            tp.process()
        join.maybe_emit(final=True)
    except BagContentError:
        raise
    except (OSError, ValueError) as exc:
        raise _bag_error(bag_dir, exc) from None
    for t in REQUIRED_TOPICS:
        if topics[t].fields is None:
            raise BagContentError(f'the bag has no readable {t} messages (needed for the '
                                  f'trace)')
    if not join.rows:
        raise BagContentError('no sample index is present in all of '
                              + ', '.join(join.rows_of))


def _log_clock(metadata: dict | None) -> dict[str, str]:
    """{'log_clock', 'note'} from the recorder's ``use_sim_time`` (empty if unknown)."""
    custom = (metadata or {}).get('custom_data') or {}
    if 'use_sim_time' not in custom:
        return {}
    if str(custom['use_sim_time']).lower() != 'true':
        return {'log_clock': 'system'}
    return {'log_clock': 'sim',
            'note': ('log times are the recorder\'s simulated /clock time: periods, jitter and '
                     'latencies are in simulated time (a lockstep run advances /clock per '
                     'sample), not wall-clock timing')}


def _timing(topics: dict[str, _Topic], join: _Join, T: float, n_expected: int | None,
            metadata: dict | None) -> dict[str, Any]:
    """The ``timing`` section: per topic, latencies from the state, joined samples."""
    timing: dict[str, Any] = {'period_s': T, 'expected_samples': n_expected, 'topics': {},
                              'latency_from_state': {}}
    timing.update(_log_clock(metadata))
    for name, tp in topics.items():
        if tp.messages:
            timing['topics'][name] = tp.timing(n_expected)
    for name, q in join.latency.items():
        if name in timing['topics'] and not topics[name].batched and q.count:
            st = q.stats()
            st['negative'] = join.latency_negative[name]
            timing['latency_from_state'][name] = st
    if COMMAND in timing['latency_from_state']:
        timing['state_to_command_latency'] = timing['latency_from_state'][COMMAND]
    timing['joined_samples'] = join.rows
    timing['rows_without_controller_status'] = join.filled.get(CONTROLLER_STATUS, 0)
    timing['late_rows'] = {t: n for t, n in join.late.items() if n}
    return timing


def _join_notes(join: _Join) -> list[str]:
    """What the join did beyond matching samples: tracking errors rebuilt, late rows."""
    notes = []
    missing = join.filled.get(CONTROLLER_STATUS, 0)
    if missing and join.reference is not None:
        notes.append(f'{CONTROLLER_STATUS}: none for {missing} of the {join.rows} analysed '
                     'samples (the controller did not compute them: a stall, or the plant in '
                     'fail-safe); their tracking error z1 = y - x_1d is rebuilt from the state '
                     'and the run\'s reference, their other controller fields are missing')
    for topic, n in join.late.items():
        if n:
            notes.append(f'{topic}: {n} row(s) recorded more than {JOIN_MARGIN} samples after '
                         'the other topics\' rows of their sample, left out (that sample was '
                         'analysed without them)')
    return notes


def _nonfinite_notes(acc: MetricsAccumulator, join: _Join) -> list[str]:
    """The accumulator's non-finite counts without the NaN rows the join filled in for
    missing optional samples (those are reported as missing), + its other notes."""
    filled = {f: join.filled.get(rec.topic, 0) for f, (rec, _) in TRACE_SOURCES.items()}
    out = []
    for name, n in sorted(acc.nonfinite.items()):
        real = n - filled.get(name, 0)
        if real > 0:
            out.append(f'{real} non-finite value(s) of {name} left out of the metrics')
    return out + list(acc.notes)


PARTIAL_STATUSES = ('interrupted', 'running', 'waiting')
"""run.json ``final_status`` values of a run that did not reach its end (``hydro-ftc run``
writes ``interrupted`` after a Ctrl-C; older launchers left ``running``)."""


def recorded_span(topics: dict[str, _Topic]) -> int:
    """Samples 0 .. span-1 are the recorded span: one past the last sample of any per-sample
    topic of the bag (0 for none)."""
    return max((tp.max_sample + 1 for tp in topics.values()), default=0)


def run_json_status(bag_dir: Path) -> str | None:
    """``final_status`` of the run.json beside the bag (``<run>/bag`` -> ``<run>/run.json``),
    None without a readable one."""
    path = Path(bag_dir).parent / 'run.json'
    try:
        doc = load_json(path, 'run record', limit=4 << 20)
    except (OSError, ValueError):
        return None
    status = doc.get('final_status') if isinstance(doc, dict) else None
    return status if isinstance(status, str) else None


def partial_run(span: int, n_expected: int | None, period_s: float, continuous: bool,
                status: str | None) -> str | None:
    """The sentence that says a run is partial, or None for a whole one.

    Partial: run.json says the run did not end (``final_status`` in :data:`PARTIAL_STATUSES`),
    or - for a run of ``sim.duration_s``, not a graph that ran until stopped - the bag's
    per-sample topics end before the expected samples (a recording interrupted, or still being
    written). The figures and metrics then cover the recorded span only."""
    recorded_s = span * period_s
    expected_s = (n_expected or 0) * period_s
    short = not continuous and n_expected is not None and span < n_expected
    if status in PARTIAL_STATUSES:
        how = (f'interrupted at {recorded_s:.1f} of {expected_s:g} s' if status == 'interrupted'
               else f'run.json says {status!r} (the run did not end): {recorded_s:.1f} of '
                    f'{expected_s:g} s recorded')
    elif short:
        how = (f'the bag holds {recorded_s:.1f} of the {expected_s:g} s expected (the recording '
               f'was interrupted, or is still being written)')
    else:
        return None
    return (f'partial run: {how}; every figure and metric covers the recorded 0-'
            f'{recorded_s:.1f} s only')


def _content_notes(topics: dict[str, _Topic], timing: dict[str, Any], n_expected: int | None,
                   span: int | None = None) -> list[str]:
    """Warnings about absent topics, schema changes, bad messages, NaN/inf, gaps. ``span``
    (a partial run, :func:`partial_run`): samples missing are counted inside the recorded span
    only (the samples after it were never recorded, which the partial-run warning says once)."""
    notes = []
    for name in REQUIRED_TOPICS + OPTIONAL_TOPICS:
        if name not in timing['topics']:
            notes.append(f'topic {name} not in the bag'
                         + (': truth metrics (detection delay, C_t, leak flows, onset) are '
                            'None' if name == PLANT_TRUTH else ''))
    for name, st in timing['topics'].items():
        tp = topics[name]
        if tp.fields is not None and tp.fields != RECORD_BY_TOPIC[name].fields:
            missing = [f for f in RECORD_BY_TOPIC[name].fields if f not in tp.fields]
            notes.append(f'{name}: recorded fields differ from the current schema'
                         + (f' (missing {", ".join(missing)})' if missing else ''))
        if st['bad_messages']:
            notes.append(f'{name}: skipped {sum(st["bad_messages"].values())} malformed '
                         'message(s) (' + ', '.join(f'{k}: {v}' for k, v in
                                                    sorted(st['bad_messages'].items())) + ')')
        if st['nonfinite_values']:
            notes.append(f'{name}: {st["nonfinite_values"]} NaN/inf value(s) in '
                         f'{st["nonfinite_rows"]} row(s), left out of the metrics')
        missing, of = st['missing'], n_expected
        if span is not None and n_expected is not None and span < n_expected:
            missing, of = missing - (n_expected - span), span
        if missing > 0:
            where = ' of the recorded span' if of != n_expected else ''
            notes.append(f'{name}: {missing} of {of} samples{where} missing '
                         f'({100.0 * missing / max(of or 0, 1):.2f} %), first '
                         f'{st["missing_first"][:5]}')
        if st.get('foreign_messages'):
            notes.append(f'{name}: {st["foreign_messages"]} message(s) of another run or '
                         'publisher (run token not this run\'s) left out')
        if st['duplicates']:
            notes.append(f'{name}: {st["duplicates"]} duplicate sample row(s) (first copy '
                         'used)')
    return notes


def _whole_trace(chunks: list[dict], n: int) -> dict[str, np.ndarray]:
    """The joined chunks as one trace dict (fields no chunk had: NaN)."""
    trace = {}
    for name in TRACE_FIELDS:
        parts = [c[name] for c in chunks if name in c]
        trace[name] = np.concatenate(parts) if parts and len(parts) == len(chunks) \
            else np.full(n, np.nan)
    return trace


def _plot_span_s(rp: RunParameters, metadata: dict | None) -> float:
    """Time span the figures' envelope is sized for: the scenario's duration, or for a
    continuous graph the bag's recorded duration."""
    T = rp.scenario.sim.control_period_s
    if rp.continuous and metadata and metadata['duration']['nanoseconds'] > 0:
        return max(metadata['duration']['nanoseconds'] * 1e-9, T)
    return rp.scenario.n_samples * T


def load_run(bag_dir: str | Path, params_path: str | Path | None = None, keep_trace: bool = False,
             on_chunk: Callable[[dict], None] | None = None,
             plot_points: int | None = 2000,
             rows_of: tuple[str, ...] = ROW_TOPICS) -> BagRun:
    """Read a bag once (and its parameters): metrics, timing, figures' data -> BagRun.

    ``bag_dir``: a bag directory, a run directory holding ``bag/``, or the bag's ``.mcap``
    file (:func:`resolve_bag`; ``BagRun.bag_dir`` is the bag directory used).

    ``keep_trace``: also keep the whole joined trace (``BagRun.trace``); ``on_chunk``: called
    with every joined chunk (dict of arrays, sample order); ``plot_points``: buckets of the
    min/max envelope for the figures (``BagRun.plot_trace``; None = no envelope); ``rows_of``:
    the topics whose common samples are the rows (:class:`_Join`; default
    :data:`ROW_TOPICS`, the analysis and the detector replay alike). The run's
    parameters: :func:`bag_run_parameters`. The expected length is ``sim.duration_s``, or
    for a graph that ran until stopped (``continuous``) the samples up to the last recorded
    state.
    """
    bag_dir = resolve_bag(bag_dir)
    metadata = read_metadata(bag_dir)
    recorded = recorded_run(bag_dir, metadata)
    rp = bag_run_parameters(bag_dir, params_path, metadata, recorded)
    for note in rp.notes:
        _warnings.warn(note, BagNoteWarning, stacklevel=2)
    T = rp.scenario.sim.control_period_s
    acc = MetricsAccumulator(T)
    consumers: list[Callable[[dict], None]] = [acc.add]
    decimator = None
    if plot_points:
        from .plots import Decimator
        decimator = Decimator(_plot_span_s(rp, metadata), plot_points, T)
        consumers.append(decimator.add)
    life = LifeCycle(rp.scenario.detector.latch)
    consumers.append(life.add)
    chunks = []
    if keep_trace:
        consumers.append(chunks.append)
    if on_chunk is not None:
        consumers.append(on_chunk)
    own_flags: list[bool] = []  # the I_m changes of the run's detector statuses (_FlagLog)

    def flag_changes(chunk: dict) -> None:
        i_m = chunk['i_m'] > 0.5
        if not len(i_m):
            return
        cut = np.flatnonzero(i_m[1:] != i_m[:-1]) + 1
        for v in [bool(i_m[0])] + [bool(i_m[j]) for j in cut[:MAX_LISTED_TRANSITIONS]]:
            if (not own_flags or own_flags[-1] != v) and len(own_flags) < MAX_LISTED_TRANSITIONS:
                own_flags.append(v)
    consumers.append(flag_changes)
    period_ns = int(round(T * 1e9))
    topics = {t: _Topic(t, period_ns) for t in REQUIRED_TOPICS + OPTIONAL_TOPICS}
    if recorded.run_id is not None:  # the run's token: other runs' messages left out
        for tp in topics.values():
            tp.token = run_token(recorded.run_id)
    scenario = rp.scenario
    join = _Join(topics, consumers, tuple(rows_of),
                 reference=lambda t_s: reference_positions(scenario, t_s))
    flags = _FlagLog()
    read_notes = []
    _stream(bag_dir, metadata, topics, join, flags, read_notes)
    flags.keep_own(own_flags)
    n_expected = rp.scenario.n_samples
    if rp.continuous:
        n_expected = topics[STATE].max_sample + 1
    timing = _timing(topics, join, T, n_expected, metadata)
    span = recorded_span(topics)
    partial = partial_run(span, n_expected, T, rp.continuous, run_json_status(bag_dir))
    notes = (([partial] if partial else []) + read_notes + list(rp.notes)
             + _content_notes(topics, timing, n_expected, span if partial else None)
             + flags.notes() + _nonfinite_notes(acc, join) + _join_notes(join))
    t0 = topics[STATE].first_log or 0
    transitions = [{'log_time_s': (ns - t0) * 1e-9, 'i_m': v} for ns, v in flags.transitions]
    trace = _whole_trace(chunks, join.rows) if keep_trace else None
    t_f, _, _ = acc.fault()
    return BagRun(bag_dir, rp.scenario, rp.params_path, acc.result(), timing,
                  decimator.result() if decimator else None, trace, transitions, metadata,
                  notes, t_f if acc.have_truth else None, acc.have_truth, rp.from_bag,
                  recorded.run_id, recorded.fault_classes, partial, life.result())
