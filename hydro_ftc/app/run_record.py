"""The run directory of ``hydro-ftc run``: its files and the rules for reusing it.

``DIR/params.yaml`` (the effective SPECS parameters, itself a valid scenario file),
``DIR/graph.yaml`` (graph parameters), ``DIR/logs/``, ``DIR/bag``, ``DIR/run.json`` (the run
record). A directory that already holds a run (a ``bag`` or a ``run.json``) is refused unless
``--overwrite``, which removes that run's files first (:func:`prepare_out_dir`). ``run.json``
is written atomically (:func:`write_run_json`).

A run claims its directory first (:func:`claim_out_dir`): an exclusive ``flock`` on the
directory itself (nothing is written for it), held by the launcher until the run ends (the
kernel drops it when the process dies, even by SIGKILL, so no stale claim is left). A second
``hydro-ftc run --out DIR`` while the first is running is refused before it writes anything,
so DIR never ends with the ``run.json`` of one run beside the ``params.yaml`` of another.
"""
import json
import os
import shutil
from pathlib import Path
from typing import Any

import yaml

from ..output import RUN_FILES, DirClaim, OutputError, claim_dir, is_bag_dir, is_run_record
from .cpu_placement import CONTROLLER_RT_PRIORITY

SUMMARY_TAG = 'HYDRO_FTC_SUMMARY '


class OutDirError(Exception):
    """``--out`` cannot be used (exit status 2, before any process starts)."""


def claim_out_dir(out: str | os.PathLike[str]) -> DirClaim:
    """Create ``out`` if needed and claim it for this process (see the module docstring;
    :func:`hydro_ftc.output.claim_dir`).

    Raises :class:`OutDirError` when another run holds it or it cannot be created.
    """
    try:
        return claim_dir(out, 'another hydro-ftc run is using it; wait for it to end or '
                              'choose another directory')
    except OutputError as exc:
        raise OutDirError(f'--out {exc}') from None


NODE_LOGS = ('recorder', 'controller', 'detector', 'plant', 'graph')
"""The processes whose ``logs/<name>.log`` a run writes: the loop and recorder nodes, or
``graph`` (the nodes composed in one process, ``--compose``)."""


def foreign_run_files(out: str | os.PathLike[str]) -> list[str]:
    """The entries of :data:`RUN_FILES` in ``out`` that a ``hydro-ftc run`` did not write
    (empty: every one present is a run's own, so ``--overwrite`` may remove them).

    A run's own: ``run.json`` a run record (:func:`hydro_ftc.output.is_run_record`);
    ``bag`` a bag directory (metadata.yaml + .mcap only); ``params.yaml`` / ``graph.yaml``
    regular files starting with the run's header line; ``logs`` a directory of
    ``<node>.log`` files and the ROS log folder ``ros/`` (``*.log`` files only). A link is
    never a run's own.
    """
    out = Path(out)
    foreign = []
    if os.path.lexists(out / 'run.json') and not is_run_record(out / 'run.json'):
        foreign.append('run.json')
    if os.path.lexists(out / 'bag') and not is_bag_dir(out / 'bag'):
        foreign.append('bag')
    for name in ('params.yaml', 'graph.yaml'):
        path = out / name
        if os.path.lexists(path) and not _has_header(path):
            foreign.append(name)
    logs = out / 'logs'
    if os.path.lexists(logs):
        own = {f'{n}.log' for n in NODE_LOGS}
        if logs.is_symlink() or not logs.is_dir():
            foreign.append('logs')
        else:
            for entry in sorted(logs.iterdir()):
                if entry.is_symlink():
                    foreign.append(f'logs/{entry.name}')
                elif entry.name == 'ros' and entry.is_dir():
                    foreign += [f'logs/ros/{e.name}' for e in sorted(entry.rglob('*'))
                                if e.is_symlink() or (e.is_file() and e.suffix != '.log')]
                elif not (entry.is_file() and entry.name in own):
                    foreign.append(f'logs/{entry.name}')
    return foreign


def _has_header(path: Path) -> bool:
    try:
        if path.is_symlink() or not path.is_file():
            return False
        with open(path, 'rb') as stream:
            return stream.read(len(RUN_HEADER)) == RUN_HEADER
    except OSError:
        return False


RUN_HEADER = b'# hydro-ftc run: '
"""The first bytes of a run's params.yaml and graph.yaml (:func:`write_params`)."""


def prepare_out_dir(out: str | os.PathLike[str], overwrite: bool = False) -> list[str]:
    """Make ``out`` (and ``out/logs``) ready for a new run; returns the removed entries.

    Refuses (:class:`OutDirError`, nothing touched) a path that is not a directory, a
    directory holding any file a run writes (:data:`RUN_FILES`) unless ``overwrite``, with
    ``overwrite`` a directory where any of them is not a hydro-ftc run's own
    (:func:`foreign_run_files`), and a directory that cannot be written (checked by writing a
    probe file, so a full disk is caught here too). Entries not of a run are never touched.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutDirError(f'--out {out}: exists and is not a directory')
    previous = [n for n in RUN_FILES if os.path.lexists(out / n)]
    removed = []
    if previous:
        if not overwrite:
            raise OutDirError(f'--out {out}: holds a previous run or files of the same names '
                              f'({", ".join(previous)}); choose another directory, remove '
                              f'them, or pass --overwrite (a hydro-ftc run only)')
        foreign = foreign_run_files(out)
        if foreign:
            shown = ', '.join(foreign[:5]) + (f' and {len(foreign) - 5} more'
                                               if len(foreign) > 5 else '')
            raise OutDirError(f'--out {out}: --overwrite removes only a run hydro-ftc wrote, '
                              f'and {shown} is not of one; nothing was removed (choose another '
                              f'directory)')
        for name in RUN_FILES:
            path = out / name
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
                removed.append(name)
            elif path.exists() or path.is_symlink():
                path.unlink()
                removed.append(name)
    try:
        (out / 'logs').mkdir(parents=True, exist_ok=True)
        probe = out / '.hydro-ftc-write-probe'
        probe.write_bytes(b'x' * 4096)
        probe.unlink()
    except OSError as exc:
        raise OutDirError(f'--out {out}: cannot write there ({exc.strerror or exc})') from None
    return removed


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    tree = {}
    for key, value in flat.items():
        node = tree
        parts = key.split('.')
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return tree


def write_params(out: Path, scenario: Any, mode: str, observers: list[str], record: bool,
                 sim_time: bool = False, compression: str | None = None,
                 intra_process: bool = True) -> tuple[Path, Path]:
    """Write DIR/params.yaml and DIR/graph.yaml; return their paths.

    ``sim_time``: run controller and detector with ``use_sim_time`` (lockstep only). Off by
    default: both take t_k from the sample's ``t_s`` field and time their timers on the steady
    clock, so a /clock subscription would only cost one DDS delivery and callback per sample
    and node. The recorder always uses sim time in lockstep (bag log times = simulated time).
    ``compression``: the recorder's chunk compression (None: its default, zstd).
    ``intra_process``: ``use_intra_process_comms`` of the loop nodes (composed: in-process
    delivery, :mod:`hydro_ftc.core.intra_process`).
    """
    out = Path(out)
    params = out / 'params.yaml'
    header = (f'# hydro-ftc run: effective parameters of scenario {scenario.name!r} '
              f'({scenario.source})\n')
    params.write_text(header + yaml.safe_dump({'/**': {'ros__parameters': _nest(
        scenario.flat())}}, sort_keys=False))
    graph = {'/**': {'ros__parameters': {'mode': mode, 'observers': ','.join(observers),
                                         'continuous': False}}}
    if mode == 'realtime':
        graph['/controller'] = {'ros__parameters': {'rt_priority': CONTROLLER_RT_PRIORITY}}
    if mode == 'lockstep':
        for name in (('controller', 'detector') if sim_time else ()):
            graph[f'/{name}'] = {'ros__parameters': {'use_sim_time': True}}
        if record:  # simulated log times from the recorded /clock (no TimeSource)
            graph['/recorder'] = {'ros__parameters': {'sim_time_from_clock': True}}
    if record:
        graph.setdefault('/recorder', {'ros__parameters': {}})
        graph['/recorder']['ros__parameters']['bag_path'] = str(out / 'bag')
        if compression:
            graph['/recorder']['ros__parameters']['compression'] = compression
    for name in () if intra_process else ('plant', 'controller', 'detector'):
        graph.setdefault(f'/{name}', {'ros__parameters': {}})
        graph[f'/{name}']['ros__parameters']['use_intra_process_comms'] = False
    gpath = out / 'graph.yaml'
    gpath.write_text('# hydro-ftc run: graph parameters (the plant is the /clock source and '
                     'does not use sim time)\n' + yaml.safe_dump(graph, sort_keys=False))
    return params, gpath


NODE_SUMMARY_TAG = 'HYDRO_FTC_NODE_SUMMARY '


def tagged_json_from_log(path: str | os.PathLike[str], tag: str) -> dict | None:
    """The JSON object of the last line of the log ``path`` that starts with ``tag`` (None if
    there is none, it is not JSON, or the log cannot be read)."""
    try:
        lines = Path(path).read_text(errors='replace').splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        if line.startswith(tag):
            try:
                value = json.loads(line[len(tag):])
            except ValueError:
                return None
            return value if isinstance(value, dict) else None
    return None


def tagged_lines_from_log(path: str | os.PathLike[str], tag: str) -> list[dict]:
    """The JSON objects of every line of the log ``path`` that starts with ``tag``, in order
    (lines that are not a JSON object are skipped; [] if the log cannot be read)."""
    try:
        lines = Path(path).read_text(errors='replace').splitlines()
    except OSError:
        return []
    out = []
    for line in lines:
        if line.startswith(tag):
            try:
                value = json.loads(line[len(tag):])
            except ValueError:
                continue
            if isinstance(value, dict):
                out.append(value)
    return out


def node_summary_from_log(path: str | os.PathLike[str], node: str | None = None
                          ) -> dict | None:
    """The end-of-run summary a controller/detector printed (``HYDRO_FTC_NODE_SUMMARY``), or
    None; with ``node``, the last one that node printed (a composed log holds both)."""
    if node is None:
        return tagged_json_from_log(path, NODE_SUMMARY_TAG)
    found = [v for v in tagged_lines_from_log(path, NODE_SUMMARY_TAG) if v.get('node') == node]
    return found[-1] if found else None


def run_warnings(plant_summary: dict | None, node_summaries: dict[str, dict | None]
                 ) -> list[str]:
    """What a run lost or rejected, as sentences (empty when it was complete and clean)."""
    out = []
    ps = plant_summary or {}
    for key, n in (ps.get('rejected_inputs') or {}).items():
        out.append(f'plant rejected {n} input(s): {key}')
    if ps.get('failsafe_trips'):
        late = ps.get('failsafe_trips_plant_late') or 0
        why = (f' ({late} of them in a tick where the plant itself was late)' if late else '')
        out.append(f'plant command watchdog tripped {ps["failsafe_trips"]} time(s){why}, '
                   f'{ps.get("failsafe_samples", 0)} control period(s) under the fail-safe '
                   'command')
    if ps.get('ticks_missed'):
        out.append(f'plant skipped {ps["ticks_missed"]} realtime tick(s)')
    for name, ns in sorted((node_summaries or {}).items()):
        if not ns:
            continue
        for key, n in (ns.get('rejected_inputs') or {}).items():
            out.append(f'{name} rejected {n} input(s): {key}')
        if ns.get('samples_missing'):
            out.append(f'{name} never received {ns["samples_missing"]} sample(s) '
                       f'({ns.get("data_gaps", "?")} gap(s); no decision after each)')
        if ns.get('non_finite_outputs'):
            out.append(f'{name} replaced {ns["non_finite_outputs"]} non-finite output(s) by '
                       '0 V')
    return out


def plant_summary_from_log(path: str | os.PathLike[str]) -> dict | None:
    """A 'done' run status rebuilt from the plant's ``HYDRO_FTC_SUMMARY`` log line, or None.

    The launcher's watcher can miss the latched ``done`` when a short run ends before the
    watcher's reader has matched the plant's status writer (the plant does not wait for it);
    the plant prints the same summary to its log.
    """
    summary = tagged_json_from_log(path, SUMMARY_TAG)
    if summary is None or summary.get('samples') != summary.get('n_samples'):
        return None
    return {'state': 'done', 'summary': summary, 't_s': summary.get('sim_s'),
            'last_sample': summary.get('samples', 0) - 1, 'source': 'plant log'}


def write_run_json(out: Path, record: dict) -> Path:
    """Write ``out/run.json`` atomically (temp file, fsync, ``os.replace``); returns the path.

    Raises OSError (e.g. ENOSPC) with no partial ``run.json`` left behind; the temp file is
    removed.
    """
    path = Path(out) / 'run.json'
    tmp = path.with_name(f'.run.json.{os.getpid()}.tmp')
    text = json.dumps(record, indent=2) + '\n'
    try:
        with open(tmp, 'w', encoding='utf-8') as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise
    return path
