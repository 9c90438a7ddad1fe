"""Your topics in, ours out: the mapping file of a driver's topics (no ROS import, issue 31).

A mapping file (YAML, read through :func:`hydro_ftc.core.loader.load_yaml`) names, for each
signal the method needs, the topic a driver publishes it on, the message type
(common_interfaces), the field, the unit and a scale::

    hydro_ftc_mapping:
      period_s: 0.001          # the sample period T the samples are formed on
      max_age_s: 0.003         # a signal older than this at a sample: the sample is missing
      signals:
        y:  {topic: /joint_states, type: sensor_msgs/msg/JointState, joint: rod,
             field: position, unit: m}
        v:  {topic: /joint_states, type: sensor_msgs/msg/JointState, joint: rod,
             field: velocity, unit: m/s}                       # optional
        p1: {topic: /cyl/p_a, type: sensor_msgs/msg/FluidPressure, unit: Pa}
        p2: {topic: /cyl/p_b, type: sensor_msgs/msg/FluidPressure, unit: Pa}
        u:  {topic: /valve/cmd, type: std_msgs/msg/Float64, unit: V}
        # ps, pr optional; std_msgs/msg/Float64MultiArray takes `index: N`
      command: {topic: /valve/cmd, type: std_msgs/msg/Float64, unit: V}  # adapter only

A value in SI units is ``raw * unit factor * scale`` (:data:`UNITS`; ``scale`` defaults to 1).
Types and their fields (:data:`TYPES`): ``sensor_msgs/msg/JointState`` (``position``,
``velocity``, ``effort`` of the joint named by ``joint``), ``sensor_msgs/msg/FluidPressure``
(``fluid_pressure``), ``std_msgs/msg/Float64`` (``data``), ``std_msgs/msg/Float64MultiArray``
(``data`` at ``index``). Every error is one line naming the file, the signal, the key and what
is allowed (:class:`MappingError`). The plausibility check of the values
(:func:`check_plausible`: a unit off by 1e5 puts a chamber pressure at 35 Pa) is made on the
data, by whoever reads them (the bag reader, the adapter node).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Mapping, Optional, Tuple, Union

from . import loader

TOP_KEY = 'hydro_ftc_mapping'
SIGNALS = ('y', 'v', 'p1', 'p2', 'ps', 'pr', 'u')
"""Every signal a mapping may name (y, p1, p2, u required; v, ps, pr optional)."""
REQUIRED = ('y', 'p1', 'p2', 'u')
QUANTITY = {'y': 'position', 'v': 'velocity', 'p1': 'pressure', 'p2': 'pressure',
            'ps': 'pressure', 'pr': 'pressure', 'u': 'command', 'command': 'command'}
UNITS: Dict[str, Dict[str, float]] = {
    'position': {'m': 1.0, 'mm': 1e-3, 'um': 1e-6, 'in': 0.0254},
    'velocity': {'m/s': 1.0, 'mm/s': 1e-3, 'in/s': 0.0254},
    'pressure': {'Pa': 1.0, 'kPa': 1e3, 'MPa': 1e6, 'bar': 1e5, 'psi': 6894.757293168},
    'command': {'V': 1.0, 'mV': 1e-3},
}
"""Allowed units of each quantity and their factor to SI (m, m/s, Pa, V)."""
PLAUSIBLE = {'position': (0.0, 10.0), 'velocity': (0.0, 10.0), 'pressure': (1e4, 1e9),
             'command': (0.0, 1e3)}
"""What the data must look like after the unit (:func:`check_plausible`): position, velocity
and command: the largest |value| at most the upper bound (m, m/s, V); a pressure: the median
within [1e4, 1e9] Pa (0.1 bar .. 10 kbar) - a bar value read as Pa is ~35 Pa, a Pa value
read as bar ~3.5e11 Pa."""
JOINT_STATE = 'sensor_msgs/msg/JointState'
FLUID_PRESSURE = 'sensor_msgs/msg/FluidPressure'
FLOAT64 = 'std_msgs/msg/Float64'
FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
TYPES = {JOINT_STATE: ('position', 'velocity', 'effort'), FLUID_PRESSURE: ('fluid_pressure',),
         FLOAT64: ('data',), FLOAT64_MULTI_ARRAY: ('data',)}
"""Supported message types and their fields (the first is the default field)."""
SIGNAL_KEYS = ('topic', 'type', 'field', 'joint', 'index', 'unit', 'scale')
DEFAULT_PERIOD_S = 0.001
DEFAULT_MAX_AGE_S = 0.003


class MappingError(ValueError):
    """A mapping file, or the data it points at, is wrong (one line naming the signal)."""


@dataclass(frozen=True)
class SignalMap:
    """Where one signal comes from: topic, full type name, field, joint / index, SI factor."""

    signal: str
    topic: str
    type_name: str
    field: str
    joint: Optional[str]
    index: Optional[int]
    unit: str
    scale: float

    @property
    def factor(self) -> float:
        """raw value * this = SI value."""
        return UNITS[QUANTITY[self.signal]][self.unit] * self.scale


@dataclass(frozen=True)
class SignalMapping:
    """A validated mapping file."""

    source: str
    period_s: float
    max_age_s: float
    signals: Dict[str, SignalMap]
    command: Optional[SignalMap]

    def topics(self) -> Dict[str, str]:
        """{topic: full type name} of every mapped signal (not the command)."""
        return {s.topic: s.type_name for s in self.signals.values()}


def full_type(name: str) -> str:
    """``pkg/msg/Type`` of ``pkg/Type`` or ``pkg/msg/Type``."""
    parts = name.split('/')
    return f'{parts[0]}/msg/{parts[-1]}' if len(parts) == 2 else name


def _number(value: Any, where: str, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(
            float(value)) or not lo < float(value) <= hi:
        raise MappingError(f'{where}: value {loader.describe(value)} is not a number in '
                           f'({lo:g}, {hi:g}]')
    return float(value)


def parse_signal(name: str, entry: Any, source: str, quantity: Optional[str] = None
                 ) -> SignalMap:
    """The :class:`SignalMap` of one ``signals:`` entry (MappingError naming the signal)."""
    where = f'{source}: signal {name!r}'
    if not isinstance(entry, dict):
        raise MappingError(f'{where}: expected a mapping with keys {", ".join(SIGNAL_KEYS)}, '
                           f'got {loader.describe(entry)}')
    for key in entry:
        if key not in SIGNAL_KEYS:
            raise MappingError(f'{where}: unknown key {loader.describe_key(key)}; allowed: '
                               f'{", ".join(SIGNAL_KEYS)}')
    topic = entry.get('topic')
    if not isinstance(topic, str) or not topic.startswith('/') or len(topic) > 256:
        raise MappingError(f'{where}: key \'topic\': {loader.describe(topic)} is not a topic '
                           f'name (a string starting with /)')
    type_name = entry.get('type')
    if not isinstance(type_name, str) or full_type(type_name) not in TYPES:
        raise MappingError(f'{where}: key \'type\': {loader.describe(type_name)} not '
                           f'supported; allowed: {", ".join(TYPES)}')
    type_name = full_type(type_name)
    fields = TYPES[type_name]
    field = entry.get('field', fields[0])
    if field not in fields:
        raise MappingError(f'{where}: key \'field\': {loader.describe(field)} is not a field '
                           f'of {type_name}; allowed: {", ".join(fields)}')
    joint = entry.get('joint')
    if type_name == JOINT_STATE:
        if not isinstance(joint, str) or not joint:
            raise MappingError(f'{where}: key \'joint\': {type_name} needs the joint name '
                               f'(a string), got {loader.describe(joint)}')
    elif joint is not None:
        raise MappingError(f'{where}: key \'joint\' is only for {JOINT_STATE}')
    index = entry.get('index')
    if type_name == FLOAT64_MULTI_ARRAY:
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < 2 ** 31:
            raise MappingError(f'{where}: key \'index\': {type_name} needs the index of the '
                               f'value in data (an integer >= 0), got {loader.describe(index)}')
    elif index is not None:
        raise MappingError(f'{where}: key \'index\' is only for {FLOAT64_MULTI_ARRAY}')
    units = UNITS[quantity or QUANTITY[name]]
    unit = entry.get('unit')
    if unit not in units:
        raise MappingError(f'{where}: key \'unit\': {loader.describe(unit)} is not a unit of '
                           f'a {quantity or QUANTITY[name]}; allowed: {", ".join(units)}')
    scale = _number(entry.get('scale', 1.0), f'{where}: key \'scale\'', 0.0, 1e12) \
        if 'scale' in entry else 1.0
    return SignalMap(name, topic, type_name, str(field), joint, index, str(unit), scale)


def parse_mapping(doc: Any, source: str) -> SignalMapping:
    """The :class:`SignalMapping` of a parsed mapping document (MappingError otherwise)."""
    if not isinstance(doc, dict) or TOP_KEY not in doc:
        raise MappingError(f'{source}: not a mapping file: expected the top key {TOP_KEY!r}')
    extra = [k for k in doc if k != TOP_KEY]
    if extra:
        raise MappingError(f'{source}: unknown top key {loader.describe_key(extra[0])}; '
                           f'allowed: {TOP_KEY}')
    body = doc[TOP_KEY]
    if not isinstance(body, dict):
        raise MappingError(f'{source}: {TOP_KEY}: expected a mapping, got '
                           f'{loader.describe(body)}')
    for key in body:
        if key not in ('period_s', 'max_age_s', 'signals', 'command'):
            raise MappingError(f'{source}: unknown key {loader.describe_key(key)}; allowed: '
                               'period_s, max_age_s, signals, command')
    period = _number(body.get('period_s', DEFAULT_PERIOD_S), f'{source}: key \'period_s\'',
                     0.0, 1.0)
    max_age = _number(body.get('max_age_s', DEFAULT_MAX_AGE_S),
                      f'{source}: key \'max_age_s\'', 0.0, 10.0)
    signals = body.get('signals')
    if not isinstance(signals, dict):
        raise MappingError(f'{source}: key \'signals\': expected a mapping of the signals '
                           f'{", ".join(SIGNALS)}, got {loader.describe(signals)}')
    for key in signals:
        if key not in SIGNALS:
            raise MappingError(f'{source}: signal {loader.describe_key(key)} unknown; '
                               f'allowed: {", ".join(SIGNALS)}')
    for name in REQUIRED:
        if name not in signals:
            raise MappingError(f'{source}: signal {name!r} ({QUANTITY[name]}) missing; '
                               f'required: {", ".join(REQUIRED)}')
    parsed = {name: parse_signal(name, signals[name], source) for name in SIGNALS
              if name in signals}
    command = None
    if body.get('command') is not None:
        command = parse_signal('command', body['command'], source, quantity='command')
        if command.type_name == JOINT_STATE:
            raise MappingError(f'{source}: signal \'command\': key \'type\': '
                               f'{JOINT_STATE} cannot carry a command; allowed: {FLOAT64}, '
                               f'{FLOAT64_MULTI_ARRAY}')
    return SignalMapping(source, period, max_age, parsed, command)


def load_mapping(path: Union[str, Path]) -> SignalMapping:
    """The validated mapping file ``path`` (one loader; MappingError on any problem)."""
    doc = loader.load_yaml(path, 'mapping file', error=MappingError)
    return parse_mapping(doc, str(path))


def extract(sig: SignalMap, msg: Any, source: str = '') -> float:
    """The SI value of ``sig`` in the decoded message ``msg`` (a
    :mod:`hydro_ftc.bag.cdr` object or an rclpy message: the same attribute names).

    MappingError (naming the signal) when the joint is absent, the field is empty or the
    index is out of range."""
    where = f'{source + ": " if source else ""}signal {sig.signal!r} ({sig.topic})'
    if sig.type_name == JOINT_STATE:
        names = list(msg.name)
        if sig.joint not in names:
            shown = ', '.join(repr(n) for n in names[:8]) + (' ...' if len(names) > 8 else '')
            raise MappingError(f'{where}: joint {sig.joint!r} not in the message\'s names '
                               f'({shown or "none"})')
        values = getattr(msg, sig.field)
        i = names.index(sig.joint)
        if len(values) <= i:
            raise MappingError(f'{where}: the message has no {sig.field} for joint '
                               f'{sig.joint!r} ({len(values)} values for {len(names)} joints)')
        return float(values[i]) * sig.factor
    if sig.type_name == FLUID_PRESSURE:
        return float(msg.fluid_pressure) * sig.factor
    if sig.type_name == FLOAT64:
        return float(msg if isinstance(msg, (int, float)) else msg.data) * sig.factor
    data = msg.data
    if sig.index is None or len(data) <= sig.index:
        raise MappingError(f'{where}: index {sig.index} out of range (data has '
                           f'{len(data)} values)')
    return float(data[sig.index]) * sig.factor


def check_plausible(sig: SignalMap, values: Any, source: str = '') -> None:
    """MappingError naming the signal when its SI values cannot be its quantity
    (:data:`PLAUSIBLE`; e.g. a unit off by 1e5)."""
    import numpy as np
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    where = f'{source + ": " if source else ""}signal {sig.signal!r} ({sig.topic})'
    if not len(v):
        raise MappingError(f'{where}: no finite value')
    quantity = QUANTITY.get(sig.signal, 'command')
    lo, hi = PLAUSIBLE[quantity]
    si = {'position': 'm', 'velocity': 'm/s', 'pressure': 'Pa', 'command': 'V'}[quantity]
    if quantity == 'pressure':
        med = float(np.median(v))
        if not lo <= med <= hi:
            raise MappingError(f'{where}: median {med:.4g} Pa with unit {sig.unit!r} x scale '
                               f'{sig.scale:g} is not a chamber pressure (allowed [{lo:g}, '
                               f'{hi:g}] Pa); is the unit right (bar = 1e5 Pa)?')
        return
    peak = float(np.max(np.abs(v)))
    if peak > hi:
        raise MappingError(f'{where}: |value| up to {peak:.4g} {si} with unit {sig.unit!r} x '
                           f'scale {sig.scale:g} is not a {quantity} of an actuator (allowed '
                           f'at most {hi:g} {si}); is the unit right?')


def describe_topics(types: Mapping[str, Optional[str]]) -> str:
    """'a, b, c (+N more)' of the topics of a bag, for an error."""
    names = sorted(types)
    return ', '.join(names[:8]) + (f' (+{len(names) - 8} more)' if len(names) > 8 else '')


def check_topics(mapping: SignalMapping, bag_types: Mapping[str, Optional[str]]) -> None:
    """MappingError naming the signal when its topic is not in the bag or has another type."""
    for sig in mapping.signals.values():
        if sig.topic not in bag_types:
            raise MappingError(f'{mapping.source}: signal {sig.signal!r}: topic {sig.topic!r} '
                               f'is not in the bag (its topics: '
                               f'{describe_topics(bag_types) or "none"})')
        have = bag_types[sig.topic]
        if have is not None and full_type(have) != sig.type_name:
            raise MappingError(f'{mapping.source}: signal {sig.signal!r}: topic {sig.topic!r} '
                               f'has type {full_type(have)} in the bag, the mapping says '
                               f'{sig.type_name}')


def signal_pairs(mapping: SignalMapping) -> Tuple[Tuple[str, SignalMap], ...]:
    """(name, SignalMap) of the mapped signals in :data:`SIGNALS` order."""
    return tuple((n, mapping.signals[n]) for n in SIGNALS if n in mapping.signals)
