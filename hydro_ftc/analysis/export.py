"""A run's trace out of its bag: one row per sample, named columns (no ROS).

    hydro-ftc bag export BAG --format parquet|csv --out FILE [--params FILE]
    hydro-ftc bag export BAG --format mcap --out DIR

``--format mcap`` writes a rosbag2 directory (``ros2 bag info`` opens it; Foxglove and
PlotJuggler open its ``.mcap``) with every message of BAG plus the named per-sample series
``/hydro/plot/<record>`` (``sensor_msgs/JointState``, one message per sample, also for the
batched topics; :mod:`hydro_ftc.bag.plot_series`) that the shipped layouts plot
(docs/layouts/, :mod:`hydro_ftc.analysis.layouts`). A row of a batched message is logged at
the batch's log time minus the simulated time to the batch's last row.

The rows are the bag's samples joined by the sample index k exactly as ``hydro-ftc analyze``
joins them (:func:`hydro_ftc.analysis.trace_from_bag.load_run`, one streaming pass); the
columns are :data:`hydro_ftc.core.topics.TRACE_FIELDS` - ``sample`` (int64), ``t_s``
(simulated s), then every value field of ``/hydro/state``, ``/hydro/command``,
``/hydro/controller_status``, ``/hydro/detector_status`` and ``/hydro/plant_truth`` under its
schema name with its SI unit in the name (``p1_pa``, ``z1_m``, ``fault_leak_lpm``). A sample
missing from an optional topic is NaN (empty in CSV); flags (``i_m``, ``ftc_active``, ...)
are 0.0 / 1.0. Parquet (pyarrow) is written one row group per joined chunk, CSV chunk by
chunk, so memory stays bounded for an hour-long bag. The Parquet file's schema metadata
names the topic each column comes from (``hydro_ftc.sources``, JSON).

In Python: :func:`read_trace` returns the same table as a ``pandas.DataFrame``::

    from hydro_ftc.analysis.export import read_trace
    df = read_trace('out/case2/bag')          # params.yaml beside the bag is used if present
    df.plot(x='t_s', y=['v3', 'vr'], logy=True)
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..core.topics import KEY_FIELDS, TRACE_FIELDS, TRACE_SOURCES

FORMATS = ('parquet', 'csv', 'mcap')
PLOT_QOS = {'history': 'keep_last', 'depth': 1000, 'reliability': 'reliable',
            'durability': 'volatile'}
"""QoS recorded for the /hydro/plot/* series (what the live plot_bridge offers)."""


def column_sources() -> dict[str, str]:
    """{column: topic it comes from} of the exported table."""
    out = {k: 'join key (every topic)' for k in KEY_FIELDS}
    out.update({f: rec.topic for f, (rec, _) in TRACE_SOURCES.items()})
    return out


def _columns(chunk: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The chunk as ordered columns: sample as int64, the rest float64 (NaN if absent)."""
    n = len(chunk['sample'])
    cols = {}
    for name in TRACE_FIELDS:
        v = chunk.get(name)
        if name == 'sample':
            cols[name] = np.asarray(v).astype(np.int64)
        else:
            cols[name] = (np.asarray(v, dtype=np.float64) if v is not None
                          else np.full(n, np.nan))
    return cols


class _ParquetSink:
    def __init__(self, path: Path) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq
        self.pa, self.pq = pa, pq
        fields = [pa.field(n, pa.int64() if n == 'sample' else pa.float64())
                  for n in TRACE_FIELDS]
        meta = {b'hydro_ftc.sources': json.dumps(column_sources()).encode()}
        self.schema = pa.schema(fields, metadata=meta)
        self.writer = pq.ParquetWriter(str(path), self.schema, compression='zstd')

    def write(self, cols: dict[str, np.ndarray]) -> None:
        self.writer.write_table(self.pa.Table.from_pydict(cols, schema=self.schema))

    def close(self) -> None:
        self.writer.close()


class _CsvSink:
    def __init__(self, path: Path) -> None:
        self.f = open(path, 'w', newline='')
        self.f.write(','.join(TRACE_FIELDS) + '\n')

    def write(self, cols: dict[str, np.ndarray]) -> None:
        n = len(cols['sample'])
        text = [cols['sample'].astype(str)]
        for name in TRACE_FIELDS[1:]:
            v = cols[name]
            s = np.char.mod('%.17g', v)
            s[~np.isfinite(v)] = ''
            text.append(s)
        rows = np.stack(text, axis=1) if n else np.empty((0, len(TRACE_FIELDS)), str)
        self.f.write(''.join(','.join(r) + '\n' for r in rows))

    def close(self) -> None:
        self.f.close()


def export(bag: str | Path, out: str | Path, fmt: str | None = None,
           params: str | Path | None = None, force: bool = False) -> tuple[int, Any]:
    """Write the trace of ``bag`` to ``out`` as Parquet or CSV (``fmt`` from the suffix when
    None). Returns ``(rows written, BagRun)``. Written by :mod:`hydro_ftc.output`'s rules:
    never onto an input (the bag, its run folder's files, ``params``), an existing ``out``
    only with ``force``, staged and renamed at the end (a failed export leaves nothing);
    a write error is an :class:`~hydro_ftc.output.OutputError`."""
    from ..output import Staged, write_error
    from .trace_from_bag import load_run
    out = Path(out)
    fmt = fmt or ('csv' if out.suffix.lower() == '.csv' else 'parquet')
    if fmt not in FORMATS or fmt == 'mcap':
        raise ValueError(f'--format {fmt!r}: export() writes parquet or csv (mcap: '
                         'export_plottable())')
    rows = 0
    with Staged(out, 'file', inputs=[bag, params], force=force) as stage:
        try:
            sink = _ParquetSink(stage.path) if fmt == 'parquet' else _CsvSink(stage.path)
        except OSError as exc:
            raise write_error(out, exc) from None

        def consume(chunk: dict[str, np.ndarray]) -> None:
            nonlocal rows
            cols = _columns(chunk)
            try:  # a write error is the output's, never "an unreadable bag"
                sink.write(cols)
            except OSError as exc:
                raise write_error(out, exc) from None
            rows += len(cols['sample'])

        try:
            run = load_run(bag, params, plot_points=None, on_chunk=consume)
        finally:
            try:
                sink.close()
            except OSError as exc:
                raise write_error(out, exc) from None
    return rows, run


def write_trace(trace: dict[str, np.ndarray], path: str | Path) -> int:
    """Write an offline run's trace (:func:`hydro_ftc.core.simulator.simulate`'s dict of
    arrays) to the Parquet file ``path``: the columns, types and schema metadata of
    :func:`export`, so an offline run and a graph run's ``bag export`` are read by the same
    tools. ``path`` is written as given (the caller stages it, :mod:`hydro_ftc.output`).
    Returns the rows written."""
    sink = _ParquetSink(Path(path))
    try:
        cols = _columns(trace)
        sink.write(cols)
    finally:
        sink.close()
    return len(cols['sample'])


def export_plottable(bag: str | Path, out_dir: str | Path, compression: str = 'zstd',
                     force: bool = False) -> dict[str, int]:
    """Copy ``bag`` into the rosbag2 directory ``out_dir`` adding the ``/hydro/plot/*``
    series (one JointState per sample, header.stamp = t_k). Returns {topic: messages
    written}. ``out_dir`` must not exist (with ``force`` an existing one is replaced); it is
    staged and renamed at the end (:mod:`hydro_ftc.output`). Rows that do not decode are left
    out of the series (the copy keeps the message)."""
    from ..bag import cdr
    from ..bag.metadata import read_metadata_file
    from ..bag.plot_series import JOINT_STATE, PLOT_SERIES
    from ..bag.reader import read_messages
    from ..bag.writer import BagWriter

    bag, out_dir = Path(bag), Path(out_dir)
    if not bag.is_dir():
        raise FileNotFoundError(f'bag directory {bag} does not exist')
    from ..output import Staged
    stage = Staged(out_dir, 'bag', inputs=[bag], force=force)
    meta = read_metadata_file(str(bag)) or {}
    qos = {t['topic_metadata']['name']: t['topic_metadata'].get('offered_qos_profiles')
           for t in meta.get('topics_with_message_count', []) if 'topic_metadata' in t}
    counts = {}
    declared = set()
    with stage:
        with BagWriter(stage.path, compression=compression,
                       file_name=f'{out_dir.name}_0.mcap',
                       custom_data={'hydro_ftc.plot_series': 'sensor_msgs/JointState per '
                                    'sample on /hydro/plot/<record>, header.stamp = t_k',
                                    **(meta.get('custom_data') or {})}) as w:
            for m in read_messages(bag):
                if m.topic not in declared:
                    w.add_topic(m.topic, m.type_name, qos.get(m.topic) or None)
                    declared.add(m.topic)
                w.write(m.topic, m.data, m.log_time_ns, m.publish_time_ns)
                counts[m.topic] = counts.get(m.topic, 0) + 1
                series = PLOT_SERIES.get(m.topic)
                if series is None:
                    continue
                try:
                    fields, rows = cdr.decode_rows(m.data)
                except (cdr.CdrError, ValueError):
                    continue
                if tuple(fields) != series.fields or not len(rows):
                    continue
                if series.topic not in declared:
                    w.add_topic(series.topic, JOINT_STATE, PLOT_QOS)
                    declared.add(series.topic)
                t_last = rows[-1, 1]
                for row, data in zip(rows, series.encode_rows(rows)):
                    dt_ns = int(round((t_last - row[1]) * 1e9)) if np.isfinite(row[1]) else 0
                    w.write(series.topic, data, m.log_time_ns - dt_ns,
                            m.publish_time_ns - dt_ns)
                    counts[series.topic] = counts.get(series.topic, 0) + 1
    return counts


def read_trace(bag: str | Path, params: str | Path | None = None,
               columns: Sequence[str] | None = None) -> Any:
    """The trace of a bag as a ``pandas.DataFrame``: one row per sample, the columns of
    :data:`hydro_ftc.core.topics.TRACE_FIELDS` (or ``columns``, a subset), index 0..n-1.

    ``df.attrs`` holds ``bag``, ``scenario``, ``controller``, ``period_s``, ``metrics`` (the
    run's :func:`hydro_ftc.core.metrics.compute_metrics` keys), ``warnings`` and
    ``sources`` ({column: topic})."""
    import pandas as pd

    from .trace_from_bag import load_run
    parts = []
    run = load_run(bag, params, plot_points=None, on_chunk=lambda c: parts.append(_columns(c)))
    names = list(columns) if columns else list(TRACE_FIELDS)
    unknown = [c for c in names if c not in TRACE_FIELDS]
    if unknown:
        raise KeyError(f'{", ".join(unknown)}: not a trace column; columns are '
                       f'{", ".join(TRACE_FIELDS)}')
    data = {c: (np.concatenate([p[c] for p in parts]) if parts else np.zeros(0))
            for c in names}
    df = pd.DataFrame(data)
    df.attrs.update({'bag': str(run.bag_dir), 'scenario': run.scenario.name,
                     'controller': run.scenario.design.controller,
                     'period_s': run.scenario.sim.control_period_s,
                     'metrics': run.metrics(), 'warnings': list(run.warnings),
                     'sources': {c: s for c, s in column_sources().items() if c in names}})
    return df


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog='hydro-ftc bag export',
        description='write a bag\'s trace as a table: one row per sample, named columns '
                    '(sample, t_s, then every field of the five per-sample topics)')
    ap.add_argument('bag', help='bag directory (rosbag2: metadata.yaml + .mcap)')
    ap.add_argument('--out', required=True,
                    help='output file (.parquet or .csv), or a new directory for mcap')
    ap.add_argument('--format', choices=FORMATS, default=None,
                    help='parquet or csv: the trace as a table (default: from the --out '
                         'suffix, else parquet); mcap: a copy of the bag with named per-sample '
                         'series for Foxglove / PlotJuggler')
    ap.add_argument('--params', default=None,
                    help='parameter file of the run (default: params.yaml beside the bag)')
    ap.add_argument('--force', action='store_true',
                    help='replace an existing --out (a file, or for mcap a bag directory); '
                         'never an input of the export')
    return ap


def main(argv: list[str] | None = None) -> int:
    """``hydro-ftc bag export``; returns the exit code (0 ok, 2 bad input)."""
    from ..core.params import ParameterError
    from ..output import OutputError
    from .trace_from_bag import BagContentError
    args = _parser().parse_args(argv)
    if args.format == 'mcap':
        try:
            counts = export_plottable(args.bag, args.out, force=args.force)
        except (FileNotFoundError, OutputError, ValueError, OSError) as exc:
            print(f'hydro-ftc bag export: {exc}', file=sys.stderr)
            return 2
        plot = {t: n for t, n in counts.items() if t.startswith('/hydro/plot/')}
        print(f'{args.out}: {sum(counts.values())} messages, of them '
              + ', '.join(f'{t} {n}' for t, n in sorted(plot.items()))
              + ' (open the .mcap in Foxglove or PlotJuggler with docs/layouts/)',
              file=sys.stderr)
        return 0
    try:
        rows, run = export(args.bag, args.out, args.format, args.params, force=args.force)
    except (FileNotFoundError, OutputError, ParameterError, BagContentError, ValueError,
            OSError) as exc:
        print(f'hydro-ftc bag export: {exc}', file=sys.stderr)
        return 2
    for w in run.warnings:
        print(f'warning: {w}', file=sys.stderr)
    print(f'{args.out}: {rows} rows x {len(TRACE_FIELDS)} columns', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
