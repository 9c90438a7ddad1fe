"""Expansion of a :class:`~hydro_ftc.campaign.spec.Spec` into runs.

Runs = points x grid x random samples, each repeated ``repetitions`` times, in that order
(point-major, repetition last). Everything is a function of the spec alone:

* random samples come from ``numpy.random.Generator(PCG64(seed))`` drawn in sample order, key
  by key in spec order;
* every run has a ``run_id`` = sha256 of its varied values and repetition (16 hex digits), so
  a resumed campaign recognises the runs it already has;
* the measurement noise seed ``sensor.seed`` of a run (when the scenario has that key and the
  spec does not set it) is derived from the campaign seed, the point's values and the
  repetition: it does not depend on the point's position, so adding points to a spec leaves
  the others' noise unchanged. Keys listed in the spec's ``common_noise`` are left out of it:
  runs that differ only in those keys see the same noise (common random numbers).

Size: a campaign holds every run (and its validated scenario, ~4 KiB each, measured 3.5 KiB)
in memory before the first one starts, so :func:`count_runs` computes the number of runs
from typing import Any
from the spec alone (points x grid x random samples x repetitions, nothing expanded) and
:func:`check_run_count` refuses a spec whose runs would not fit: more than
:data:`MAX_RUNS`, or more than half of the available memory at :data:`BYTES_PER_RUN`. The
command line prints the count before it runs anything (``--dry-run``: only the count).
"""
from __future__ import annotations
from typing import TYPE_CHECKING, Any

import dataclasses
import hashlib
import itertools
import json
import math
from dataclasses import dataclass

import numpy as np

from ..core.params import SPECS, ParameterError, available_memory_bytes, with_overrides
from .spec import LABEL, SpecError, run_factors

if TYPE_CHECKING:
    from ..core.params import Scenario
    from .spec import Spec

SEED_KEY = 'sensor.seed'
MAX_RUNS = 1_000_000
"""At most this many runs per campaign (~4 GiB of run records and scenarios, and ~8 minutes
of validation before the first run); split a larger study into several specs."""
BYTES_PER_RUN = 4096
"""Memory of one run before it runs: its Run record and validated Scenario (3.5 KiB
measured with a 10,000-run spec)."""
MEMORY_FRACTION = 0.5
"""Share of ``MemAvailable`` the expanded runs may take."""


def count_runs(spec: Spec) -> tuple[int, str]:
    """(number of runs, breakdown text) of ``spec``, computed without expanding it."""
    factors = run_factors(len(spec.points), spec.grid, spec.random_n if spec.random else 0,
                          spec.repetitions)
    total = math.prod(n for _, n in factors)
    text = ' x '.join(f'{n:,} {name}{"" if n == 1 else "s"}' for name, n in factors)
    return total, text


DURATION_KEY = 'sim.duration_s'


def scenario_seconds(spec: Spec) -> float:
    """Simulated seconds of all the runs of ``spec`` (each run's ``sim.duration_s``, summed),
    from the spec's factors without expanding it: the work a campaign is."""
    base = float(spec.base_scenario().flat()[DURATION_KEY])
    n_grid = math.prod(len(v) for v in spec.grid.values()) if spec.grid else 1
    drawn = ([float(r[DURATION_KEY]) for r in sample_random(spec)]
             if DURATION_KEY in spec.random else None)
    n_random = spec.random_n if spec.random else 1
    total = 0.0
    for point in spec.points or [{}]:     # a random value wins over the grid's, the grid's
        if drawn is not None:              # over the point's (as in :func:`points`)
            total += sum(drawn) * n_grid
        elif DURATION_KEY in spec.grid:
            values = spec.grid[DURATION_KEY]
            total += sum(float(v) for v in values) * (n_grid // len(values)) * n_random
        else:
            total += float(point.get(DURATION_KEY, base)) * n_grid * n_random
    return total * spec.repetitions


def run_limit(available: int | None = None) -> int:
    """The most runs a campaign may have here: :data:`MAX_RUNS`, or fewer if half of the
    available memory (``available`` bytes; read from /proc/meminfo if None) holds fewer."""
    available = available_memory_bytes() if available is None else available
    if not available:
        return MAX_RUNS
    return max(1, min(MAX_RUNS, int(MEMORY_FRACTION * available) // BYTES_PER_RUN))


def check_run_count(spec: Spec, available: int | None = None) -> int:
    """The number of runs of ``spec``; :class:`SpecError` if it exceeds :func:`run_limit`."""
    total, text = count_runs(spec)
    limit = run_limit(available)
    if total > limit:
        why = (f'the limit is {MAX_RUNS:,} runs per campaign' if limit == MAX_RUNS else
               f'at ~{BYTES_PER_RUN // 1024} KiB per run only {limit:,} fit in half of the '
               f'memory available now')
        raise SpecError(f'{spec.path}: the spec makes {total:,} runs ({text}); {why}: '
                        f'split it into several specs, or use fewer repetitions, random '
                        f'samples or grid values')
    return total


@dataclass(frozen=True)
class Run:
    """One scenario of a campaign."""

    index: int          # position in the expansion (the table's row order)
    point: int          # point index (repetitions of a point share it)
    rep: int            # repetition 0 .. repetitions-1
    run_id: str
    values: dict        # the varied scenario values of the point (+ sensor.seed)
    seed: int | None    # sensor.seed of the run (None: no noise model / set by the spec)
    label: str | None = None   # the point's label (figures), not part of run_id


def _canon(values: dict) -> str:
    return json.dumps({k: values[k] for k in sorted(values)}, sort_keys=True,
                      separators=(',', ':'), default=repr)


def _hash_int(text: str, bits: int = 63) -> int:
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], 'big') >> (64 - bits)


def derive_seed(campaign_seed: int, values: dict, rep: int) -> int:
    """The deterministic ``sensor.seed`` of repetition ``rep`` of the point ``values``,
    within the key's allowed range."""
    spec = SPECS.get(SEED_KEY)
    lo = int(spec.lo) if spec is not None and spec.lo > -float('inf') else 0
    hi = int(spec.hi) if spec is not None and spec.hi < float('inf') else 2 ** 31 - 1
    h = _hash_int(f'{campaign_seed}|{_canon(values)}|{rep}')
    return lo + h % (hi - lo + 1)


def sample_random(spec: Spec) -> list[dict[str, Any]]:
    """The ``random.n`` samples (list of dicts) of the spec, deterministic in ``spec.seed``."""
    if not spec.random:
        return [{}]
    rng = np.random.Generator(np.random.PCG64(spec.seed))
    out = []
    for _ in range(spec.random_n):
        s = {}
        for key, (form, args) in spec.random.items():
            if form == 'uniform':
                v = float(rng.uniform(args[0], args[1]))
            elif form == 'loguniform':
                v = float(np.exp(rng.uniform(np.log(args[0]), np.log(args[1]))))
            elif form == 'randint':
                v = int(rng.integers(args[0], args[1], endpoint=True))
            else:
                v = args[int(rng.integers(0, len(args)))]
            if SPECS[key].kind == 'int':
                v = int(round(v))
            s[key] = SPECS[key].check(v, f'{spec.path}: random.params')
        out.append(s)
    return out


def points(spec: Spec) -> list[dict[str, Any]]:
    """The points of the spec (list of dicts of varied values), in expansion order."""
    base_points = spec.points or [{}]
    grid_keys = list(spec.grid)
    grid = [dict(zip(grid_keys, combo)) for combo in
            itertools.product(*(spec.grid[k] for k in grid_keys))] if grid_keys else [{}]
    rnd = sample_random(spec)
    return [{**p, **g, **r} for p in base_points for g in grid for r in rnd]


def expand(spec: Spec) -> list[Run]:
    """All runs of the spec (list of :class:`Run`), in table order; a spec of more runs than
    fit is refused before anything is built (:func:`check_run_count`)."""
    check_run_count(spec)
    derive = SEED_KEY in SPECS and SEED_KEY not in spec.set and SEED_KEY not in \
        spec.varied_keys
    runs = []
    for ip, values in enumerate(points(spec)):
        label = values.pop(LABEL, None)
        for rep in range(spec.repetitions):
            seed = derive_seed(spec.seed, {k: v for k, v in values.items()
                                           if k not in spec.common_noise}, rep) \
                if derive else None
            vals = dict(values)
            if seed is not None:
                vals[SEED_KEY] = seed
            run_id = hashlib.sha256(f'{_canon(values)}|{rep}'.encode()).hexdigest()[:16]
            runs.append(Run(len(runs), ip, rep, run_id, vals, seed, label))
    return runs


def build_scenarios(spec: Spec, runs: list[Run], base: Scenario | None = None) -> list[Scenario]:
    """The validated :class:`~hydro_ftc.core.params.Scenario` of each run (same order)."""
    base = spec.base_scenario() if base is None else base
    out = []
    for r in runs:
        try:
            scen = with_overrides(base, r.values)
        except ParameterError as exc:
            raise SpecError(f'{spec.path}: point {r.point} {_canon(r.values)}: {exc}') from None
        out.append(dataclasses.replace(scen, name=f'{spec.name}/{r.run_id}',
                                       source=spec.path))
    return out
