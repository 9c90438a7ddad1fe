"""The results table of a campaign: ``DIR/results.csv`` plus its schema
``DIR/results.schema.json`` (every column's name, type, unit and meaning, the spec's digest).

One row per run, written as batches finish (any order) and rewritten in run order when the
campaign completes, so an interrupted and resumed campaign ends with the same bytes as an
uninterrupted one: floats are written as ``repr(float)`` (shortest round trip), missing values
as an empty field, booleans as ``true``/``false``. A run already in the table is not run again;
an incomplete last line (a crash while writing) is dropped. ``results.parquet`` is written
beside the CSV only if pyarrow is installed (it is not a dependency).

The FDI benchmark indices (DAMADICS actuator benchmark) of a run are taken from the metrics
dict when the core provides them and otherwise derived here from the keys it always has
(:func:`indices`).
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Sequence, cast

from ..core.loader import load_json
from ..core.params import SPECS
from ..core.plant import fault_active

if TYPE_CHECKING:
    from ..core.params import Scenario

RESULTS = 'results.csv'
SCHEMA = 'results.schema.json'
SCHEMA_VERSION = 3
SYNC_INTERVAL_S = 1.0


@dataclass(frozen=True)
class Column:
    name: str
    type: str           # 'int' | 'float' | 'bool' | 'str'
    unit: str = ''
    description: str = ''


KEY_COLUMNS = (
    Column('run_index', 'int', '', 'position of the run in the expansion (row order)'),
    Column('point', 'int', '', 'point index (the repetitions of a point share it)'),
    Column('rep', 'int', '', 'Monte Carlo repetition 0 .. repetitions-1'),
    Column('run_id', 'str', '', 'sha256 of the point values and repetition (16 hex digits)'),
)

METRIC_COLUMNS = (
    Column('faulty', 'bool', '', 'a fault class set (fault.ct, an external leak, a supply '
           'drop, a bias, a friction or valve-gain scale other than 1) and T_f before the end '
           'of the run'),
    Column('t_f_s', 'float', 's', 'fault time T_f of the scenario'),
    Column('first_detection_s', 'float', 's', 'first time with I_m = 1 (any cause)'),
    Column('detection_delay_s', 'float', 's', 'first I_m rise while the fault is in force - '
           'T_f (empty if not detected; an alarm latched before T_f is no detection)'),
    Column('detected', 'bool', '', 'faulty and I_m rose while the fault (of any class) was '
           'in force'),
    Column('alarm_latched_at_onset', 'bool', '', 'I_m was already 1 at T_f (a false alarm '
           'still latched)'),
    Column('false_alarm', 'bool', '', 'I_m = 1 at some time with no fault in force (before '
           'T_f; fault-free: at all)'),
    Column('first_false_alarm_s', 'float', 's', 'first time with I_m = 1 and no fault in '
           'force'),
    Column('false_detection_rate', 'float', '', 'false alarm time / fault-free time '
           '(DAMADICS r_fd)'),
    Column('true_detection_rate', 'float', '', 'alarm time from the detection on / time with '
           'the fault in force (DAMADICS r_td)'),
    Column('fault_time_s', 'float', 's', 'time with the fault in force (T_end - T_f)'),
    Column('fault_free_time_s', 'float', 's', 'time without a fault in force: the false-alarm '
           'exposure'),
    Column('alarm_time_before_fault_s', 'float', 's', 'time with I_m = 1 before T_f'),
    Column('alarm_time_total_s', 'float', 's', 'time with I_m = 1'),
    Column('raw_violation_time_s', 'float', 's', 'time with V3 > Vr (before persistence)'),
    Column('max_v3_over_vr', 'float', '', 'max V3/Vr over t >= 1 s (the start-up, where '
           'V3/Vr = 1 by construction, left out)'),
    Column('fault_leak_at_detection_lpm', 'float', 'L/min', '|fault leak flow| at the '
           'detection (a magnitude)'),
    Column('max_fault_leak_flow_lpm', 'float', 'L/min', 'max |fault leak flow| eta C_t '
           'sqrt|P_L| over the run'),
    Column('max_leak_flow_lpm', 'float', 'L/min', 'max |total internal leak flow|'),
    Column('ct_true', 'float', 'm^3/(s*sqrt(Pa))', 'true C_t'),
    Column('theta_hat_final', 'float', 'm^3/(s*sqrt(Pa))', 'final FTC estimate theta_hat'),
    Column('theta_hat_rel_error', 'float', '', '|theta_hat - C_t| / C_t at the end of the '
           'fault (empty when the FTC adaptation never ran: NRC, or not detected)'),
    Column('rms_z1_m_1_to_tf', 'float', 'm', 'rms tracking error z1 over [1 s, T_f)'),
    Column('max_abs_z1_m_1_to_tf', 'float', 'm', 'max |z1| over [1 s, T_f)'),
    Column('rms_z1_m_last5', 'float', 'm', 'rms z1 over the last 5 s'),
    Column('max_abs_z1_m_last5', 'float', 'm', 'max |z1| over the last 5 s'),
    Column('recovery_time_s', 'float', 's', 'FTC recovery: time from the detection until |z1| '
           'stays at or below its pre-fault max for 1 s (empty if censored)'),
    Column('recovery_censored', 'bool', '', 'detected, but the run ended before |z1| stayed '
           'below its pre-fault max for the hold window'),
    Column('max_abs_u_v', 'float', 'V', 'max |u|'),
    Column('true_fault_class', 'str', '', 'the fault class in force at the end of the run '
           '(plant truth; none, multiple, or a class of hydro_ftc.core.isolation.CLASSES)'),
    Column('fault_size', 'float', '', 'the size of the fault class of the first episode, in '
           'the unit of its fault.* key (fault_size_unit); empty without a fault or for '
           'multiple'),
    Column('fault_size_unit', 'str', '', 'the unit of fault_size'),
    Column('isolated_class', 'str', '', 'the isolation decision at the end of the run'),
    Column('isolation_verdict', 'str', '', 'the isolation decision at the end of the first '
           'fault episode against its class: right, wrong or undecided (none or unknown); '
           'empty without a fault'),
    Column('isolation_time_s', 'float', 's', 'time the final decision was reached (held to '
           'the end; empty if none)'),
    Column('detection_to_isolation_s', 'float', 's', 'isolation_time_s - first_detection_s '
           '(empty unless both)'),
    Column('sim_seconds', 'float', 's', 'simulated time T_end'),
    Column('samples', 'int', '', 'control samples'),
)


def _g(m: dict, key: str) -> float | None:
    v = m.get(key)
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def indices(metrics: dict, scenario: 'Scenario') -> dict[str, Any]:
    """The table's metric columns of one run (``{name: value}``): the core's value where it
    gives one, else derived from the keys every metrics dict has."""
    m = metrics
    t_f = float(scenario.fault.t_f_s)
    t_end = _g(m, 'sim_seconds')
    if t_end is None:
        t_end = scenario.n_samples * scenario.sim.control_period_s
    faulty = fault_active(scenario.fault) and t_f < t_end
    first = _g(m, 'first_detection_s')
    before = _g(m, 'alarm_time_before_fault_s')
    total = _g(m, 'alarm_time_total_s') or 0.0
    if before is None:
        before = 0.0 if not faulty and not total else (total if not faulty else None)
    pre = t_f if faulty else t_end
    out = {c.name: _g(m, c.name) for c in METRIC_COLUMNS if c.type == 'float'}
    out['samples'] = None if m.get('samples') is None else int(m['samples'])
    out['true_fault_class'] = m.get('true_fault_class')
    out['isolated_class'] = m.get('isolated_class')
    out['isolation_verdict'] = m.get('isolation_verdict')
    out['faulty'] = faulty
    out['t_f_s'] = t_f
    out['sim_seconds'] = t_end
    out['alarm_time_before_fault_s'] = before
    eps = m.get('episodes')
    if eps:
        out['fault_size'] = eps[0].get('fault_size')
        out['fault_size_unit'] = eps[0].get('fault_size_unit')
    if eps is not None:      # the core's episode definitions (hydro_ftc/core/metrics.py)
        out['detected'] = bool(faulty and eps and eps[0]['first_detection_s'] is not None)
        out['alarm_latched_at_onset'] = bool(eps[0]['alarm_latched_at_onset']) if eps \
            else None
        out['recovery_censored'] = m.get('recovery_censored')
        out['false_alarm'] = m.get('first_false_alarm_s') is not None or bool(
            before is not None and before > 0.0)
    else:                    # metrics of an older core: derived from the keys it has
        out['detected'] = bool(faulty and first is not None and first >= t_f - 1e-12)
        out['false_alarm'] = bool(before is not None and before > 0.0) or bool(
            first is not None and (not faulty or first < t_f - 1e-12))
    if eps is None and out['detection_delay_s'] is None and faulty and first is not None:
        out['detection_delay_s'] = first - t_f
    if eps is None and m.get('first_false_alarm_s') is None:
        out['first_false_alarm_s'] = first if (first is not None and (
            not faulty or first < t_f - 1e-12)) else None
    if eps is None and m.get('false_detection_rate') is None:
        out['false_detection_rate'] = (before / pre) if (before is not None and pre > 0) \
            else None
    if eps is None and m.get('true_detection_rate') is None:
        out['true_detection_rate'] = (max(total - before, 0.0) / (t_end - t_f)) \
            if (faulty and before is not None) else None
    return out


def param_columns(keys: Sequence[str]) -> tuple:
    """Columns of the varied scenario keys (type and unit from ``params.SPECS``)."""
    kinds = {'float': 'float', 'int': 'int', 'bool': 'bool', 'str': 'str'}
    return tuple(Column(k, kinds[SPECS[k].kind], SPECS[k].unit, SPECS[k].description)
                 for k in keys)


LABEL_COLUMN = Column('label', 'str', '', 'the point\'s label in the spec (figures)')


def columns_for(param_keys: Sequence[str], labels: bool = False) -> tuple:
    return KEY_COLUMNS + ((LABEL_COLUMN,) if labels else ()) + param_columns(param_keys) + \
        METRIC_COLUMNS


def format_value(value: Any, kind: str) -> str:
    if value is None:
        return ''
    if kind == 'bool':
        return 'true' if value else 'false'
    if kind == 'int':
        return str(int(value))
    if kind == 'float':
        v = float(value)
        return repr(v) if math.isfinite(v) else ''
    return str(value)


def parse_value(text: str, kind: str) -> Any:
    if text == '':
        return None
    if kind == 'bool':
        return text == 'true'
    if kind == 'int':
        return int(text)
    if kind == 'float':
        return float(text)
    return text


def _csv_line(values: Sequence) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator='\n').writerow(values)
    return buf.getvalue()


class TableMismatch(ValueError):
    """DIR holds the table of another spec (or another schema)."""


class ResultsTable:
    """``DIR/results.csv`` of one spec: the rows already there, appending, final rewrite."""

    def __init__(self, out_dir: str | Path, columns: Sequence, digest: str,
                 meta: dict | None = None) -> None:
        self.dir = Path(out_dir)
        self.columns = tuple(columns)
        self.digest = digest
        self.meta = dict(meta or {})
        self.path = self.dir / RESULTS
        self.schema_path = self.dir / SCHEMA
        self.header = _csv_line([c.name for c in self.columns])
        self.lines = {}          # run_id -> (run_index, line)
        self._fh: IO[str] | None = None
        self._synced = -1e9

    def schema(self) -> dict[str, Any]:
        return {'schema_version': SCHEMA_VERSION, 'table': RESULTS, 'spec_sha256': self.digest,
                **self.meta, 'format': {'float': 'repr (shortest round trip)', 'missing': '',
                                        'bool': 'true/false', 'rows': 'sorted by run_index'},
                'columns': [asdict(c) for c in self.columns]}

    def open(self) -> set:
        """Load the rows already in the table (checking it belongs to this spec) and open it
        for appending. Returns the set of run_ids present."""
        self.dir.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            if self.schema_path.exists():
                try:
                    old = load_json(self.schema_path, 'results schema')
                except ValueError:   # InputError: not a regular file, too large, not JSON
                    old = {}
                old = old if isinstance(old, dict) else {}
                if old.get('spec_sha256') != self.digest:
                    raise TableMismatch(
                        f'{self.path}: holds the results of another spec (spec_sha256 '
                        f'{str(old.get("spec_sha256"))[:12]}..., this spec {self.digest[:12]}'
                        f'...); use another --out or --overwrite')
            data = self.path.read_text()
            complete = data if data.endswith('\n') else data[:data.rfind('\n') + 1]
            lines = complete.splitlines(keepends=True)
            if lines and lines[0] != self.header:
                raise TableMismatch(f'{self.path}: its columns differ from this spec\'s; use '
                                    f'another --out or --overwrite')
            idx = [c.name for c in self.columns].index
            for line in lines[1:]:
                row = next(csv.reader([line]))
                if len(row) != len(self.columns):
                    raise TableMismatch(f'{self.path}: malformed row {line.strip()[:80]!r}')
                self.lines[row[idx('run_id')]] = (int(row[idx('run_index')]), line)
            if complete != data:
                with open(self.path, 'r+') as fh:
                    fh.truncate(len(complete.encode()))
        else:
            self.path.write_text(self.header)
        _atomic_write(self.schema_path, json.dumps(self.schema(), indent=1) + '\n')
        self._fh = open(self.path, 'a')
        return set(self.lines)

    def append(self, rows: list[dict]) -> None:
        """Append rows (dicts by column name) and flush them to disk."""
        fh = cast(IO[str], self._fh)  # set by open()
        for row in rows:
            line = _csv_line([format_value(row.get(c.name), c.type) for c in self.columns])
            self.lines[row['run_id']] = (int(row['run_index']), line)
            fh.write(line)
        fh.flush()
        now = time.monotonic()
        if now - self._synced >= SYNC_INTERVAL_S:   # a crash loses at most ~1 s of rows
            os.fsync(fh.fileno())
            self._synced = now

    def close(self) -> None:
        if self._fh is not None:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None

    def finalize(self) -> Path:
        """Rewrite the table sorted by run_index (atomically); Parquet if pyarrow exists."""
        self.close()
        body = ''.join(line for _, line in sorted(self.lines.values()))
        _atomic_write(self.path, self.header + body)
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            return self.path
        write_parquet(self.path, self.columns, self.dir / 'results.parquet')
        return self.path


def _atomic_write(path: Path, text: str) -> None:
    from ..output import write_text
    write_text(path, text, force=True)  # exclusive temp file in the folder, fsync, rename


def read_table(out_dir: str | Path) -> tuple[list, list[dict]]:
    """(columns, rows) of ``DIR/results.csv``, values typed by the schema."""
    out_dir = Path(out_dir)
    schema = load_json(out_dir / SCHEMA, 'results schema', error=TableMismatch)
    cols = [Column(**c) for c in schema['columns']]
    with open(out_dir / RESULTS, newline='') as fh:
        reader = csv.reader(fh)
        header = next(reader)
        if header != [c.name for c in cols]:
            raise TableMismatch(f'{out_dir / RESULTS}: header does not match {SCHEMA}')
        rows = [{c.name: parse_value(v, c.type) for c, v in zip(cols, r)} for r in reader
                if len(r) == len(cols)]
    rows.sort(key=lambda r: r['run_index'])
    return cols, rows


def write_parquet(csv_path: Path, columns: Sequence, path: Path) -> None:
    """``results.parquet`` (optional: only called when pyarrow is importable)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    _, rows = read_table(Path(csv_path).parent)
    table = pa.Table.from_arrays([arrow_column([r[c.name] for r in rows], c.type)
                                  for c in columns], names=[c.name for c in columns])
    pq.write_table(table, path)


def arrow_column(values: Sequence[Any], kind: str) -> Any:
    """``values`` (a column's, None for empty) as a pyarrow array of the column type ``kind``,
    built from its buffers: the array ``pa.array(values, type)`` gives
    (``test_campaign_spec.py``), without pyarrow's first ``pa.array``, which imports pandas
    (~0.4 s at the end of every campaign)."""
    import numpy as np
    import pyarrow as pa
    n = len(values)
    valid = np.fromiter((v is not None for v in values), dtype=bool, count=n)
    nulls = n - int(np.count_nonzero(valid))
    mask = pa.py_buffer(np.packbits(valid, bitorder='little')) if nulls else None
    if kind == 'str':
        data = [v.encode('utf-8') if v is not None else b'' for v in values]
        offsets = np.zeros(n + 1, dtype=np.int32)
        np.cumsum([len(x) for x in data], out=offsets[1:])
        return pa.Array.from_buffers(pa.string(), n, [mask, pa.py_buffer(offsets),
                                                     pa.py_buffer(b''.join(data))], nulls)
    if kind == 'bool':
        bits = np.fromiter((bool(v) for v in values), dtype=bool, count=n)
        return pa.Array.from_buffers(pa.bool_(), n, [mask, pa.py_buffer(
            np.packbits(bits, bitorder='little'))], nulls)
    dtype, typ = (np.int64, pa.int64()) if kind == 'int' else (np.float64, pa.float64())
    arr = np.fromiter((0 if v is None else v for v in values), dtype=dtype, count=n)
    return pa.Array.from_buffers(typ, n, [mask, pa.py_buffer(arr)], nulls)
