"""Running a campaign: batches of scenarios through :func:`hydro_ftc.core.batch.simulate_batch`,
in this process (``workers=1``), on a process pool (``workers=N``) or on a Dask distributed
scheduler (``scheduler='tcp://HOST:PORT'``).

Each batch is one task: ``simulate_batch`` over ``spec.batch_size`` scenarios, then the
table's indices of each (:func:`hydro_ftc.campaign.table.indices`), so only a few hundred
bytes per scenario travel back. At most ``2 x workers`` batches are in flight. Rows are
appended to ``DIR/results.csv`` as batches finish and the table is rewritten in run order at
the end: the engine, the worker count and any interruption leave the final table unchanged.
A progress line with the rate and the ETA goes to stderr.
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import sys
import time
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING, Sequence, TextIO

import yaml

from ..core.loader import load_json
from ..output import claim_dir, write_text
from .expand import build_scenarios, expand
from .table import ResultsTable, columns_for, indices

if TYPE_CHECKING:
    from ..core.params import Scenario
    from .spec import Spec

STOP_AFTER_ENV = 'HYDRO_FTC_CAMPAIGN_STOP_AFTER'
"""Test hook: stop (as if interrupted) once at least this many new runs are in the table."""
CORE_ENV = 'HYDRO_FTC_CAMPAIGN_CORE'
"""Default of ``core``: ``batch`` (hydro_ftc.core.batch.simulate_batch) or ``reference``."""
CORES = ('batch', 'reference')


def default_core() -> str:
    core = os.environ.get(CORE_ENV, 'batch') or 'batch'
    if core not in CORES:
        raise ValueError(f'{CORE_ENV}={core!r}: allowed {", ".join(CORES)}')
    return core


def reference_batch(scenarios: Sequence[Scenario]) -> list[dict]:
    """The one-scenario simulator over a batch (what simulate_batch must equal to 1e-9)."""
    from ..core.simulator import simulate
    return [simulate(s)[1] for s in scenarios]


def compile_notice(core: str, workers: int = 1) -> str | None:
    """What the first batch will cost before any run finishes (None if nothing notable): the
    compiled core is built by numba on first use (~20 s on this VM, once per source version;
    then each worker of a pool loads it from the on-disk cache in ~0.3-4 s, unless the
    campaign's process had run it before it forked them)."""
    if core != 'batch':
        return None
    from ..core import batch
    d = batch.cache_dir()
    # numba keeps each source directory's entries in <cache>/<dir name>_<sha1 of its path>
    src = os.path.dirname(os.path.abspath(batch.__file__))
    sub = d / f'{os.path.basename(src)}_{hashlib.sha1(src.encode()).hexdigest()}'
    try:
        warm = any(sub.glob('*run_compiled*.nbi'))
    except OSError:
        warm = False
    if warm:
        return (f'each of the pool\'s {workers} workers loads the compiled core from {d} '
                f'(~0.3-4 s)' if workers > 1 else None)
    return (f'compiling the core with numba (~20 s, once; cached in {d}); the first runs '
            f'finish after that')


class CampaignInterrupted(RuntimeError):
    """The campaign stopped before every run was in the table (rerun to resume)."""


def run_batch(scenarios: Sequence[Scenario], core: str = 'batch') -> list[dict]:
    """One task: metrics of ``scenarios`` via ``simulate_batch`` (``core='batch'``) or the
    reference simulator -> the table's indices."""
    if core == 'reference':
        simulate_batch = reference_batch
    else:
        from ..core.batch import simulate_batch
    metrics = simulate_batch(list(scenarios))
    if len(metrics) != len(scenarios):
        raise RuntimeError(f'simulate_batch returned {len(metrics)} results for '
                           f'{len(scenarios)} scenarios')
    return [indices(m, s) for m, s in zip(metrics, scenarios)]


class Progress:
    """``campaign NAME: 40/100 runs (40 %), 12.3 runs/s, 246 scenario-s/s, ETA 0:05``."""

    def __init__(self, name: str, total: int, skipped: int, stream: TextIO | None = sys.stderr,
                 interval_s: float = 0.5) -> None:
        self.name, self.total, self.skipped = name, total, skipped
        self.stream = stream
        self.tty = bool(stream is not None and getattr(stream, 'isatty', lambda: False)())
        self.interval = interval_s if self.tty else 5.0
        self.t0 = time.monotonic()
        self.last = -1e9
        self.done = 0
        self.printed = -1
        self.sim_s = 0.0

    @staticmethod
    def _hms(s: float) -> str:
        s = int(round(s))
        return f'{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}' if s >= 3600 else \
            f'{s // 60}:{s % 60:02d}'

    def line(self) -> str:
        wall = max(time.monotonic() - self.t0, 1e-9)
        rate = self.done / wall
        eta = (self.total - self.done) / rate if rate > 0 else float('nan')
        pct = 100.0 * self.done / self.total if self.total else 100.0
        skip = f', {self.skipped} already in the table' if self.skipped else ''
        return (f'campaign {self.name}: {self.done}/{self.total} runs ({pct:.0f} %), '
                f'{rate:.3g} runs/s, {self.sim_s / wall:.4g} scenario-s/s, '
                f'ETA {self._hms(eta) if eta == eta else "?"}{skip}')

    def update(self, n: int, sim_s: float, force: bool = False) -> None:
        self.done += n
        self.sim_s += sim_s
        now = time.monotonic()
        if self.stream is None or (not force and now - self.last < self.interval) or (
                force and self.printed == self.done):
            return
        self.last = now
        self.printed = self.done
        self.stream.write(('\r' + self.line() + '\x1b[K') if self.tty else self.line() + '\n')
        self.stream.flush()

    def finish(self) -> None:
        if self.stream is not None:
            self.update(0, 0.0, force=True)
            if self.tty:
                self.stream.write('\n')
            self.stream.flush()


class _Local:
    name = 'local'

    def __init__(self, core: str) -> None:
        self.core = core
        self.q = deque()

    def submit(self, batch: tuple) -> None:
        self.q.append(batch)

    def next_done(self) -> tuple[tuple, list[dict]]:
        batch = self.q.popleft()
        return batch, run_batch(batch[1], self.core)

    def in_flight(self) -> int:
        return len(self.q)

    def close(self, cancel: bool = False) -> None:
        self.q.clear()


def _worker_ready() -> int:
    return os.getpid()


def _worker_init(core: str, parent_pid: int) -> None:
    """A pool worker's first acts: die with the campaign's process (``parent_pid``), and the
    compiled core loaded (for the batch core) - at once if that process had it when it forked
    the worker, else from numba's on-disk cache (``hydro_ftc/campaign/preload.py``).

    A worker outliving a campaign killed by SIGKILL would hold its directory's claim
    (:data:`BUSY`) and the pool's pipes (it never sees their end: it holds both ends) for ever
    (:func:`hydro_ftc.core.realtime.die_with_parent`)."""
    from ..core.realtime import die_with_parent
    die_with_parent(parent_pid, signal.SIGKILL)
    if core == 'batch':
        from . import preload  # noqa: F401 - importing it loads the core


class _Pool:
    """The process pool. :meth:`start` forks its workers from this process (start method
    ``fork``, on the caller's thread, before the executor starts any thread of its own), so each
    starts with what this process has imported and loaded - the compiled core too, when this
    process has run it - instead of an interpreter and a load of its own; each then loads the
    core if it lacks it (:func:`_worker_init`) while the caller expands the spec
    (:func:`run_campaign`)."""

    name = 'pool'

    def __init__(self, workers: int, core: str) -> None:
        import concurrent.futures as cf
        import multiprocessing as mp
        self.core = core
        self.cf = cf
        self.ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context('fork'),
                                         initializer=_worker_init,
                                         initargs=(core, os.getpid()))
        self.workers = workers
        self.futs = {}
        self._started: list = []

    def start(self) -> None:
        """Fork every worker now (the first submit forks them all); each loads the core while
        the caller goes on."""
        self._started = [self.ex.submit(_worker_ready) for _ in range(self.workers)]

    def _wait_started(self) -> None:
        for f in self._started:
            f.result()
        self._started = []

    def submit(self, batch: tuple) -> None:
        self._wait_started()
        self.futs[self.ex.submit(run_batch, batch[1], self.core)] = batch

    def next_done(self) -> tuple[tuple, list[dict]]:
        done, _ = self.cf.wait(list(self.futs), return_when=self.cf.FIRST_COMPLETED)
        fut = min(done, key=lambda f: self.futs[f][0][0].index)
        batch = self.futs.pop(fut)
        return batch, fut.result()

    def in_flight(self) -> int:
        return len(self.futs)

    def close(self, cancel: bool = False) -> None:
        self._wait_started()
        self.ex.shutdown(wait=True, cancel_futures=cancel)


class _Dask:
    name = 'dask'

    def __init__(self, address: str, core: str) -> None:
        self.core = core
        try:
            from distributed import Client, as_completed
        except ImportError:
            raise RuntimeError('--scheduler needs Dask distributed: pip install '
                               '"dask[distributed]" (see requirements-dev.txt)') from None
        self.client = Client(address, timeout=30, set_as_default=False)
        self.done = as_completed(loop=self.client.loop)
        self.futs = {}

    def submit(self, batch: tuple) -> None:
        fut = self.client.submit(run_batch, batch[1], self.core, pure=False)
        self.futs[fut.key] = (fut, batch)
        self.done.add(fut)

    def next_done(self) -> tuple[tuple, list[dict]]:
        fut = next(self.done)
        _, batch = self.futs.pop(fut.key)
        return batch, fut.result()

    def in_flight(self) -> int:
        return len(self.futs)

    def n_workers(self) -> int:
        return max(len(self.client.scheduler_info().get('workers', {})), 1)

    def close(self, cancel: bool = False) -> None:
        if cancel and self.futs:
            self.client.cancel([f for f, _ in self.futs.values()])
        self.client.close()


def task_bounds(n: int, batch_size: int, workers: int) -> list[tuple[int, int]]:
    """``[(start, stop), ...]``: the runs ``0..n`` in run order as tasks of ``batch_size`` runs;
    with several workers the tasks shrink towards the end (each at most the runs left over
    ``2 x workers``, at least a quarter of ``batch_size``), so that the workers finish nearly
    together instead of one waiting for the other's last full batch (a 16-run batch of 20 s
    runs is ~0.3 s of one core). Which task a run is in changes no result: each run is
    simulated alone and the table is written in run order."""
    out = []
    a = 0
    low = max(1, batch_size // 4)
    while a < n:
        size = batch_size
        if workers > 1:
            size = max(low, min(batch_size, -(-(n - a) // (2 * workers))))
        out.append((a, min(n, a + size)))
        a += size
    return out


def _rows(batch_runs: list, results: list[dict]) -> list[dict]:
    out = []
    for run, res in zip(batch_runs, results):
        out.append({'run_index': run.index, 'point': run.point, 'rep': run.rep,
                    'run_id': run.run_id, 'label': run.label, **run.values, **res})
    return out


def _spec_copy(spec: Spec) -> str:
    raw = dict(spec.raw)
    if spec.base is not None:
        raw['base'] = str(Path(spec.base).resolve())
    return yaml.safe_dump(raw, sort_keys=False)


def run_campaign(spec: Spec, out_dir: str | Path, workers: int = 1, scheduler: str | None = None,
                 progress: TextIO | None = sys.stderr,
                 stop_after: int | None = None, report: bool = True,
                 core: str | None = None) -> dict:
    """Run every run of ``spec`` not yet in ``out_dir/results.csv``; return a summary dict.

    ``stop_after`` (or the environment variable ``HYDRO_FTC_CAMPAIGN_STOP_AFTER``) is a test
    hook: raise :class:`CampaignInterrupted` once at least that many new runs are stored.
    """
    if stop_after is None and os.environ.get(STOP_AFTER_ENV):
        stop_after = int(os.environ[STOP_AFTER_ENV])
    out = Path(out_dir)
    core = core or default_core()
    if core not in CORES:
        raise ValueError(f'core {core!r}: allowed {", ".join(CORES)}')
    runs = expand(spec)
    claim = claim_dir(out, BUSY)      # one campaign per directory, held until it returns
    try:
        return _run_claimed(spec, out, runs, workers, scheduler, progress, stop_after, report,
                            core)
    finally:
        claim.release()


BUSY = ('another campaign is writing its table here; wait for it to end or choose another '
        '--out')
"""The error of a second campaign into a directory one is running in (before it writes)."""


def _run_claimed(spec: Spec, out: Path, runs: list, workers: int, scheduler: str | None,
                 progress: TextIO | None, stop_after: int | None, report: bool,
                 core: str) -> dict:
    """:func:`run_campaign` once ``out`` is claimed."""
    # the pool's workers start (and load the compiled core) while the spec is expanded
    # (started before expand(), the pool was ready 0.1-0.4 s later: the expansion and the
    # pool's start thread contend for the GIL)
    pool = _Pool(workers, core) if workers > 1 and not scheduler and runs else None
    if pool is not None:
        pool.start()
    try:
        base = spec.base_scenario()
        keys = list(spec.varied_keys)
        if any(r.seed is not None for r in runs):
            keys.append('sensor.seed')
        labels = any(r.label for r in runs)
        table = ResultsTable(out, columns_for(keys, labels), spec.digest(),
                             meta={'campaign': spec.name, 'runs': len(runs)})
        every = build_scenarios(spec, runs, base=base)   # every point valid before any output
        have = table.open()
    except BaseException:
        if pool is not None:
            pool.close(cancel=True)
        raise
    write_text(out / 'spec.yaml', _spec_copy(spec), force=True)
    todo = [r for r in runs if r.run_id not in have]
    scenarios = [every[r.index] for r in todo]
    bs = spec.batch_size
    prog = Progress(spec.name, len(todo), len(runs) - len(todo), progress)
    notice = compile_notice(core, 1 if scheduler else workers) if todo else None
    if notice and progress is not None:
        print(f'campaign {spec.name}: {notice}', file=progress, flush=True)
    engine = _Dask(scheduler, core) if scheduler else (
        pool or (_Pool(workers, core) if workers > 1 else _Local(core)))
    parallel = engine.n_workers() if isinstance(engine, _Dask) else max(workers, 1)
    slots = 2 * parallel
    batches: deque = deque()
    for a, b in task_bounds(len(todo), bs, parallel):
        batches.append((todo[a:b], scenarios[a:b]))
    t0 = time.monotonic()
    stored = 0
    interrupted = None
    try:
        while batches or engine.in_flight():
            while batches and engine.in_flight() < slots:
                engine.submit(batches.popleft())
            (b_runs, b_scen), results = engine.next_done()
            table.append(_rows(b_runs, results))
            stored += len(b_runs)
            prog.update(len(b_runs), sum(s.n_samples * s.sim.control_period_s for s in b_scen))
            if stop_after is not None and stored >= stop_after and (batches or
                                                                    engine.in_flight()):
                interrupted = CampaignInterrupted(
                    f'stopped after {stored} new runs (test hook); rerun to resume')
                break
    except KeyboardInterrupt:
        interrupted = CampaignInterrupted(f'interrupted after {stored} new runs; rerun the '
                                          f'same command to resume')
    finally:
        try:
            engine.close(cancel=interrupted is not None or sys.exc_info()[0] is not None)
        finally:
            prog.finish()
            table.close()   # rows stored so far stay (resume)
    wall = time.monotonic() - t0
    summary = {'campaign': spec.name, 'spec': spec.path, 'spec_sha256': spec.digest(),
               'runs': len(runs), 'new_runs': stored, 'engine': engine.name,
               'workers': workers if not scheduler else engine_workers(scheduler),
               'wall_s': wall, 'scenario_seconds': prog.sim_s,
               'scenario_seconds_per_s': prog.sim_s / wall if wall > 0 else None,
               'batch_size': bs, 'core': core, 'interrupted': interrupted is not None}
    # every session is recorded, an interrupted one too, so that a resumed campaign's total
    # time is the sum of its parts, not the last part's (issue 28)
    record = out / 'campaign.json'
    try:
        sessions = load_json(record, 'campaign record').get('sessions', [])
        sessions = [x for x in sessions if isinstance(x, dict)]
    except (ValueError, AttributeError):   # InputError: absent, not a regular file, not JSON
        sessions = []
    sessions.append(dict(summary))
    summary['sessions'] = len(sessions)
    summary['wall_s_total'] = sum(float(x.get('wall_s') or 0.0) for x in sessions)
    write_text(record, json.dumps({'sessions': sessions}, indent=1) + '\n', force=True)
    if interrupted is not None:
        raise interrupted
    table.finalize()
    if report:
        from .report import write_campaign_report
        summary['report'] = str(write_campaign_report(out, spec, summary))
    return summary


def engine_workers(scheduler: str | None) -> str:
    return f'dask {scheduler}'
