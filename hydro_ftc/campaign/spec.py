"""A campaign spec (YAML): which scenarios to run, how often, and what to report.

Every key of the document is checked here; an error is a :class:`SpecError` (a
:class:`~hydro_ftc.core.params.ParameterError`) naming the file, the key (dotted path inside the
spec, e.g. ``grid.fault.ct``), the value and what is allowed. Scenario keys
(``set``, ``grid``, ``points``, ``random``) are the names of :data:`hydro_ftc.core.params.SPECS`
and each value is checked with that key's spec (type, range, unit), so a typo or an
out-of-range value is found before anything runs.

Format (all keys but ``name`` optional)::

    name: smoke                  # campaign name (report title)
    base: ../scenarios/case2.yaml  # scenario file (relative to the spec), default: defaults
    set: {sim.duration_s: 8.0}   # fixed overrides for every run
    seed: 1                      # campaign seed: random sampling and per-run sensor.seed
    repetitions: 1               # Monte Carlo repetitions per point
    batch_size: 16               # scenarios per simulate_batch call (one task)
    points:                      # explicit points (a list of {key: value}, optional label)
      - {label: case1, fault.ct: 4.5e-7, fault.mu: 10.0}
    grid:                        # Cartesian product; a value, a list, or a range
      fault.ct: [0.0, {logspace: [1.0e-9, 1.0e-6, 13]}]
      design.controller: [nrc, ftc]
    random:                      # n seeded samples
      n: 20
      params:
        fault.mu: {loguniform: [0.5, 10.0]}
    common_noise: [design.eps3]  # runs differing only in these keys see the same noise
    figures:                     # what the figures and the summary use
      detection_within_s: 1.0
      probability: 0.95
      false_alarm_max: 0.05
      leak: max_fault_leak_flow_lpm

Runs = points x grid x random (each defaults to one empty point), each repeated
``repetitions`` times. The three may not vary the same key.
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from ..core import loader
from ..core.loader import describe as _d
from ..core.loader import describe_key as _k
from ..core.params import SPECS, ParameterError, check_scenario_file, did_you_mean, load_scenario

if TYPE_CHECKING:
    from ..core.params import Scenario

TOP_KEYS = ('name', 'description', 'base', 'set', 'seed', 'repetitions', 'batch_size',
            'points', 'grid', 'random', 'figures', 'common_noise')
RANGE_FORMS = ('logspace', 'linspace', 'values')
RANDOM_FORMS = ('uniform', 'loguniform', 'choice', 'randint')
LEAK_AXES = ('max_fault_leak_flow_lpm', 'fault_leak_at_detection_lpm')
FIGURE_KEYS = {'detection_within_s': (float, 0.0, 1e6), 'probability': (float, 0.0, 1.0),
               'false_alarm_max': (float, 0.0, 1.0), 'leak': (str, LEAK_AXES, None),
               'noise_key': (str, None, None)}
FIGURE_DEFAULTS = {'detection_within_s': 1.0, 'probability': 0.95, 'false_alarm_max': 0.05,
                   'leak': 'max_fault_leak_flow_lpm', 'noise_key': None}
DEFAULT_BATCH = 16
LABEL = 'label'
"""A point may carry a ``label`` (its name in figures; not a scenario key)."""
MAX_RUNS = 10_000_000


def run_factors(n_points: int, grid: dict, random_n: int, repetitions: int
                ) -> list[tuple[str, int]]:
    """``[(what, count)]`` whose product is a spec's number of runs: points (at least one) x
    grid combinations x random samples x repetitions (the one count; expand.count_runs)."""
    factors = [('point', max(n_points, 1))]
    if grid:
        factors.append(('grid combination', math.prod(len(v) for v in grid.values())))
    if random_n:
        factors.append(('random sample', random_n))
    factors.append(('repetition', repetitions))
    return factors


class SpecError(ParameterError):
    """A campaign spec is malformed: names the file, the key and what is allowed."""


@dataclass
class Spec:
    """A validated campaign spec (``path`` is where it came from, ``text`` its bytes)."""

    name: str
    path: str
    base: str | None
    set: dict
    seed: int
    repetitions: int
    batch_size: int
    points: list
    grid: dict          # key -> list of values (ranges expanded)
    random_n: int
    random: dict        # key -> (form, args)
    figures: dict
    description: str = ''
    raw: dict = field(default_factory=dict)
    common_noise: tuple = ()
    """Varied keys left out of the noise seed: runs that differ only in them get the same
    ``sensor.seed`` (common random numbers, e.g. the candidate settings of design-threshold)."""

    @property
    def varied_keys(self) -> list[str]:
        """Scenario keys that change between runs, in spec order (points, grid, random)."""
        keys = []
        for p in self.points:
            keys += [k for k in p if k not in keys and k != LABEL]
        keys += [k for k in self.grid if k not in keys]
        keys += [k for k in self.random if k not in keys]
        return keys

    def digest(self) -> str:
        """sha256 of the canonical spec content: the same digest, the same table."""
        canon = {'base_file': _base_digest(self.base), 'set': self.set, 'seed': self.seed,
                 'repetitions': self.repetitions, 'points': self.points, 'grid': self.grid,
                 'random_n': self.random_n,
                 'random': {k: [f, a] for k, (f, a) in self.random.items()}}
        if self.common_noise:
            canon['common_noise'] = sorted(self.common_noise)
        text = json.dumps(canon, sort_keys=True, default=repr)
        return hashlib.sha256(text.encode()).hexdigest()

    def base_scenario(self) -> 'Scenario':
        """The scenario every run starts from (``base`` + ``set``), validated."""
        try:
            return load_scenario(self.base, dict(self.set))
        except ParameterError as exc:
            raise SpecError(f'{self.path}: key "set" / "base": {exc}') from None


def _base_digest(base: Any) -> str | None:
    if base is None:
        return None
    try:
        return hashlib.sha256(loader.read_input(base, 'scenario file')).hexdigest()
    except loader.InputError:
        return str(base)


def _fail(path: str, key: str, msg: str) -> None:
    raise SpecError(f'{path}: key {_k(key)}: {msg}')


def _scenario_key(path: str, where: str, key: str) -> str:
    if not isinstance(key, str) or key not in SPECS:
        hint = did_you_mean(key) or \
            f'; scenario keys are the names of hydro_ftc.core.params.SPECS (groups ' \
            f'{", ".join(sorted({k.split(".")[0] for k in SPECS}))})'
        _fail(path, f'{where}.{key}', f'{_k(key)} is not a hydro_ftc parameter{hint}')
    return key


def _check_value(path: str, where: str, key: str, value: Any) -> Any:
    try:
        return SPECS[key].check(value, f'{path}: {where}')
    except ParameterError as exc:
        raise SpecError(str(exc)) from None


def _number(path: str, key: str, value: Any, kind: Callable = float, lo: Any = -math.inf,
            hi: Any = math.inf) -> Any:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (
            isinstance(value, float) and not math.isfinite(value)):
        _fail(path, key, f'value {_d(value)} is not a finite number; allowed [{lo:g}, {hi:g}]')
    if kind is int:
        if isinstance(value, float) and not value.is_integer():
            _fail(path, key, f'value {_d(value)} is not an integer')
        value = int(value)
    if not lo <= value <= hi:
        _fail(path, key, f'value {_d(value)} outside the allowed range [{lo:g}, {hi:g}]')
    return kind(value)


def _clean(x: float) -> float:
    """A float rounded to 12 significant digits (1e-8, not 1.0000000000000002e-08)."""
    return float(f'{x:.12g}')


def expand_range(path: str, where: str, key: str, item: Any) -> list:
    """The values of one grid entry element: a scalar or a range dict -> list of values."""
    if not isinstance(item, dict):
        return [_check_value(path, where, key, item)]
    if len(item) != 1 or next(iter(item)) not in RANGE_FORMS:
        _fail(path, where, f'a range must be one of {{logspace: [a, b, n]}}, '
                           f'{{linspace: [a, b, n]}}, {{values: [...]}}; got {_d(item)}')
    form, args = next(iter(item.items()))
    if form == 'values':
        if not isinstance(args, list) or not args:
            _fail(path, f'{where}.values', 'expected a non-empty list')
        return [_check_value(path, where, key, v) for v in args]
    if SPECS[key].kind not in ('float', 'int'):
        _fail(path, where, f'{form} needs a numeric key; {_d(key)} is {SPECS[key].kind}')
    if not isinstance(args, list) or len(args) != 3:
        _fail(path, f'{where}.{form}', f'expected [first, last, count], got {_d(args)}')
    a = _number(path, f'{where}.{form}[0]', args[0])
    b = _number(path, f'{where}.{form}[1]', args[1])
    n = _number(path, f'{where}.{form}[2]', args[2], int, 1, 100_000)
    if form == 'logspace':
        if a <= 0 or b <= 0:
            _fail(path, f'{where}.logspace', f'first and last must be > 0 (got {_d(a)}, {_d(b)}); '
                                             f'add 0 as a separate list element')
        la, lb = math.log10(a), math.log10(b)
        vals = [a] if n == 1 else [10 ** (la + (lb - la) * i / (n - 1)) for i in range(n)]
    else:
        vals = [a] if n == 1 else [a + (b - a) * i / (n - 1) for i in range(n)]
    vals = [_clean(v) for v in vals]
    if SPECS[key].kind == 'int':
        vals = sorted(set(int(round(v)) for v in vals))
    return [_check_value(path, where, key, v) for v in vals]


def _grid(path: str, grid: Any) -> dict[str, list]:
    if not isinstance(grid, dict):
        _fail(path, 'grid', f'expected a mapping of scenario keys to values, got {_d(grid)}')
    out = {}
    for key, entry in grid.items():
        _scenario_key(path, 'grid', key)
        where = f'grid.{key}'
        items = entry if isinstance(entry, list) else [entry]
        if not items:
            _fail(path, where, 'empty list: give at least one value')
        vals = []
        for i, item in enumerate(items):
            vals += expand_range(path, f'{where}[{i}]' if isinstance(entry, list) else where,
                                 key, item)
        out[key] = vals
    return out


def _points(path: str, points: Any) -> list[dict]:
    if not isinstance(points, list) or not points:
        _fail(path, 'points', f'expected a non-empty list of {{key: value}} mappings, '
                              f'got {_d(points)}')
    out = []
    for i, p in enumerate(points):
        if not isinstance(p, dict):
            _fail(path, f'points[{i}]', f'expected a mapping of scenario keys to values, '
                                        f'got {_d(p)}')
        q = {}
        for key, value in p.items():
            if key == LABEL:
                if not isinstance(value, str) or not value:
                    _fail(path, f'points[{i}].label', f'expected a non-empty string, got '
                                                      f'{_d(value)}')
                q[key] = value
                continue
            _scenario_key(path, f'points[{i}]', key)
            q[key] = _check_value(path, f'points[{i}].{key}', key, value)
        out.append(q)
    return out


def _random(path: str, rnd: Any) -> tuple[int, dict]:
    if not isinstance(rnd, dict) or set(rnd) - {'n', 'params'} or 'params' not in rnd:
        _fail(path, 'random', 'expected {n: COUNT, params: {KEY: {uniform|loguniform|choice|'
                              f'randint: ...}}}}, got {_d(rnd)}')
    n = _number(path, 'random.n', rnd.get('n', 1), int, 1, MAX_RUNS)
    params = rnd['params']
    if not isinstance(params, dict) or not params:
        _fail(path, 'random.params', 'expected a non-empty mapping of scenario keys to '
                                     'distributions')
    out = {}
    for key, dist in params.items():
        _scenario_key(path, 'random.params', key)
        where = f'random.params.{key}'
        if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in RANDOM_FORMS:
            _fail(path, where, f'expected one of {{uniform: [lo, hi]}}, {{loguniform: [lo, hi]}}'
                               f', {{randint: [lo, hi]}}, {{choice: [...]}}; got {_d(dist)}')
        form, args = next(iter(dist.items()))
        if form == 'choice':
            if not isinstance(args, list) or not args:
                _fail(path, f'{where}.choice', 'expected a non-empty list')
            args = [_check_value(path, where, key, v) for v in args]
        else:
            if not isinstance(args, list) or len(args) != 2:
                _fail(path, f'{where}.{form}', f'expected [lo, hi], got {_d(args)}')
            kind = int if form == 'randint' else float
            lo = _number(path, f'{where}.{form}[0]', args[0], kind)
            hi = _number(path, f'{where}.{form}[1]', args[1], kind)
            if hi < lo or (form == 'loguniform' and lo <= 0):
                _fail(path, f'{where}.{form}', f'need {"0 < " if form == "loguniform" else ""}'
                                               f'lo <= hi, got [{_d(lo)}, {_d(hi)}]')
            if SPECS[key].kind not in ('float', 'int') or (
                    form == 'randint' and SPECS[key].kind != 'int'):
                _fail(path, where, f'{form} does not fit the {SPECS[key].kind} key {_d(key)}')
            _check_value(path, where, key, lo)
            _check_value(path, where, key, hi)
            args = [lo, hi]
        out[key] = (form, args)
    return n, out


def _figures(path: str, figs: Any) -> dict:
    if figs is None:
        return dict(FIGURE_DEFAULTS)
    if not isinstance(figs, dict):
        _fail(path, 'figures', f'expected a mapping, got {_d(figs)}')
    out = dict(FIGURE_DEFAULTS)
    for key, value in figs.items():
        if key not in FIGURE_KEYS:
            _fail(path, f'figures.{key}', f'unknown; allowed: {", ".join(FIGURE_KEYS)}')
        kind, lo, hi = FIGURE_KEYS[key]
        if kind is float:
            value = _number(path, f'figures.{key}', value, float, lo, hi)
        elif key == 'leak':
            if value not in LEAK_AXES:
                _fail(path, 'figures.leak', f'value {_d(value)} not allowed; allowed: '
                                            f'{", ".join(LEAK_AXES)}')
        elif value is not None:
            _scenario_key(path, 'figures', value)
        out[key] = value
    return out


def parse_spec(doc: Any, path: str = '<spec>', base_dir: str | Path | None = None) -> Spec:
    """A :class:`Spec` from a parsed YAML document; every error names ``path`` and the key."""
    if not isinstance(doc, dict):
        raise SpecError(f'{path}: expected a mapping with keys {", ".join(TOP_KEYS)}, found '
                        f'{type(doc).__name__}')
    for key in doc:
        if key not in TOP_KEYS:
            _fail(path, key, f'unknown top-level key; allowed: {", ".join(TOP_KEYS)}')
    name = doc.get('name', Path(path).stem)
    if not isinstance(name, str) or not name:
        _fail(path, 'name', f'expected a non-empty string, got {_d(name)}')
    if not re.fullmatch(r'[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}', name):
        # it names the default output folder out/campaigns/<name>: never a path out of it
        _fail(path, 'name', f'{_d(name)}: letters, digits, "_", "-" and "." only (not first), '
                            f'at most 100 characters')
    base = doc.get('base')
    if base is not None:
        if not isinstance(base, str):
            _fail(path, 'base', f'expected a scenario file path, got {_d(base)}')
        cand = Path(base)
        if not cand.is_absolute():
            rel = (Path(base_dir) / cand) if base_dir is not None else cand
            cand = rel if rel.is_file() or not cand.is_file() else cand
        if not cand.is_file():
            _fail(path, 'base', f'scenario file {_d(base, 400)} not found (relative paths are '
                                f'taken from the spec file\'s directory)')
        try:
            check_scenario_file(cand)
        except ParameterError as exc:
            _fail(path, 'base', str(exc))
        base = str(cand)
    fixed = doc.get('set') or {}
    if not isinstance(fixed, dict):
        _fail(path, 'set', f'expected a mapping of scenario keys to values, got {_d(fixed)}')
    fixed = {_scenario_key(path, 'set', k): _check_value(path, f'set.{k}', k, v)
             for k, v in fixed.items()}
    seed = _number(path, 'seed', doc.get('seed', 0), int, 0, 2 ** 63 - 1)
    reps = _number(path, 'repetitions', doc.get('repetitions', 1), int, 1, 1_000_000)
    batch = _number(path, 'batch_size', doc.get('batch_size', DEFAULT_BATCH), int, 1, 100_000)
    points = _points(path, doc['points']) if 'points' in doc else []
    grid = _grid(path, doc['grid']) if 'grid' in doc else {}
    rnd_n, rnd = _random(path, doc['random']) if 'random' in doc else (0, {})
    seen = {}
    for where, keys in (('points', {k for p in points for k in p}), ('grid', set(grid)),
                        ('random', set(rnd))):
        for k in sorted(keys):
            if k in seen:
                _fail(path, f'{where}.{k}', f'also varied in {_d(seen[k])}; vary a key in one '
                                            f'place only')
            seen[k] = where
    n_runs = math.prod(n for _, n in run_factors(len(points), grid, rnd_n, reps))
    if n_runs > MAX_RUNS:
        _fail(path, 'grid', f'{n_runs} runs; at most {MAX_RUNS} allowed')
    description = doc.get('description', '')
    if not isinstance(description, str):
        _fail(path, 'description', 'expected a string')
    common = doc.get('common_noise') or []
    if not isinstance(common, list) or not all(isinstance(k, str) for k in common):
        _fail(path, 'common_noise', f'expected a list of varied keys, got {_d(common)}')
    for k in common:
        if k not in seen:
            _fail(path, f'common_noise.{k}', f'not a varied key; varied: '
                                             f'{", ".join(seen) or "none"}')
    spec = Spec(name=name, path=str(path), base=base, set=fixed, seed=seed, repetitions=reps,
                batch_size=batch, points=points, grid=grid, random_n=rnd_n, random=rnd,
                figures=_figures(path, doc.get('figures')), description=description,
                raw=copy.deepcopy(doc), common_noise=tuple(common))
    return spec


def load_spec(path: str | Path) -> Spec:
    """Read and validate the campaign spec file ``path``."""
    path = Path(path)
    doc = loader.load_yaml(path, 'campaign spec', error=SpecError)
    if doc is None:
        raise SpecError(f'{path}: file is empty; expected a campaign spec mapping')
    return parse_spec(doc, str(path), base_dir=path.parent)
