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
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from dataclasses import dataclass

import numpy as np

from ..core.params import SPECS, ParameterError, with_overrides
from .spec import LABEL, SpecError

SEED_KEY = 'sensor.seed'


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


def _canon(values):
    return json.dumps({k: values[k] for k in sorted(values)}, sort_keys=True,
                      separators=(',', ':'), default=repr)


def _hash_int(text, bits=63):
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], 'big') >> (64 - bits)


def derive_seed(campaign_seed, values, rep):
    """The deterministic ``sensor.seed`` of repetition ``rep`` of the point ``values``,
    within the key's allowed range."""
    spec = SPECS.get(SEED_KEY)
    lo = int(spec.lo) if spec is not None and spec.lo > -float('inf') else 0
    hi = int(spec.hi) if spec is not None and spec.hi < float('inf') else 2 ** 31 - 1
    h = _hash_int(f'{campaign_seed}|{_canon(values)}|{rep}')
    return lo + h % (hi - lo + 1)


def sample_random(spec):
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


def points(spec):
    """The points of the spec (list of dicts of varied values), in expansion order."""
    base_points = spec.points or [{}]
    grid_keys = list(spec.grid)
    grid = [dict(zip(grid_keys, combo)) for combo in
            itertools.product(*(spec.grid[k] for k in grid_keys))] if grid_keys else [{}]
    rnd = sample_random(spec)
    return [{**p, **g, **r} for p in base_points for g in grid for r in rnd]


def expand(spec):
    """All runs of the spec (list of :class:`Run`), in table order."""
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


def build_scenarios(spec, runs, base=None):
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
