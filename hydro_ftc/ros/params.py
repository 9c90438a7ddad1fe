"""ROS 2 parameters of the graph nodes, derived from the one declaration in
:mod:`hydro_ftc.core.params` (:data:`~hydro_ftc.core.params.SPECS`, physics and run, and
:data:`~hydro_ftc.core.params.NODE_SPECS`, graph-node settings): a ``ParameterDescriptor`` per
spec (description with unit and range, ``FloatingPointRange``/``IntegerRange`` where both
bounds are finite, ``read_only`` unless ``live``), the declared default.

Start-up is validated *before* ROS sees the values (:func:`load_node_values`: every
``--params-file`` once, blocks ``/**``, ``/*``, ``/<node>``, ``<node>``, and every ``-p``;
unknown keys with the "did you mean" hint, bad values with the
:class:`~hydro_ftc.core.params.ParameterError` text, the cross-field rules), then handed to the
node as ``parameter_overrides``. At run time :class:`ParameterGuard` checks each set with its
spec and the cross-field rules (rclpy itself rejects values outside a finite descriptor range,
naming key and range); a rejected set keeps the old value.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter

from ..core import loader
from ..core import params as core
from ..core.params import (DEFAULTS, NODE_DEFAULTS, NODE_SPECS, SPECS, ParameterError, Spec,
                           check_relations, did_you_mean, spec_of)

__all__ = ['DEFAULTS', 'NODE_DEFAULTS', 'NODE_SPECS', 'NODE_GROUPS', 'WRITABLE', 'ROS_BUILTIN',
           'ParameterGuard', 'current_values', 'declare', 'descriptor', 'load_node_values',
           'node_parameter_names', 'observer_names', 'overrides_for_node', 'ros_arguments',
           'scenario_of', 'startup_or_exit']

ROS_BUILTIN = ('use_sim_time', 'start_type_description_service')
"""Parameters rclpy declares itself; allowed in files, not validated here."""

NODE_GROUPS = {
    'plant': ('plant', 'fault', 'sensor', 'sim'),
    'controller': ('plant', 'design', 'trajectory', 'mismatch', 'sim'),
    'detector': ('plant', 'design', 'detector', 'isolation', 'trajectory', 'mismatch', 'sim'),
    'adapter': ('plant', 'sim'),
}
"""SPECS groups each node declares (the fault lives only in the plant; the adapter, in the
plant's place, uses plant.ki_apv and sim.*)."""
ROS_NAMES = {'adapter': 'plant'}
"""Node names whose ROS name differs: the adapter takes the plant's (controller and detector
follow the run of ``/plant``); its parameter file blocks may use either."""
ADAPTER_ONLY = 'adapter.'
""":data:`NODE_SPECS` settings with this prefix are declared by the adapter only."""

WRITABLE = {node: {k for k in SPECS if k.split('.')[0] in groups and SPECS[k].live}
            for node, groups in NODE_GROUPS.items()}
"""Parameters that may change while running: the declared ``live`` ones among a node's groups
(all others, and every :data:`NODE_SPECS` setting, are read_only)."""

_TYPES = {'float': ParameterType.PARAMETER_DOUBLE, 'int': ParameterType.PARAMETER_INTEGER,
          'bool': ParameterType.PARAMETER_BOOL, 'str': ParameterType.PARAMETER_STRING}


def node_parameter_names(node_name: str) -> List[str]:
    """SPECS names (in SPECS order) and NODE_SPECS names declared by ``node_name``."""
    groups = NODE_GROUPS[node_name]
    return [k for k in SPECS if k.split('.')[0] in groups] + [
        k for k in NODE_SPECS if node_name == 'adapter' or not k.startswith(ADAPTER_ONLY)]


def descriptor(spec: Spec, read_only: bool) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of a :class:`~hydro_ftc.core.params.Spec`."""
    unit = f' [{spec.unit}]' if spec.unit else ''
    d = ParameterDescriptor(
        name=spec.name, type=_TYPES[spec.kind],
        description=f'{spec.description}{unit}; allowed: {spec.range_text()}',
        additional_constraints=f'allowed: {spec.range_text()} {spec.unit}'.rstrip(),
        read_only=read_only)
    if math.isfinite(spec.lo) and math.isfinite(spec.hi):
        if spec.kind == 'float':
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.lo),
                                                         to_value=float(spec.hi), step=0.0)]
        elif spec.kind == 'int':
            d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi),
                                            step=1)]
    return d


# --- start-up: parameter files and -p overrides ------------------------------------------

def ros_arguments(args: Optional[Sequence[str]]
                  ) -> Tuple[List[str], List[Tuple[str, str]]]:
    """``(params_files, overrides)`` from the ``--ros-args`` part of a command line.

    ``overrides`` is a list of ``(name, raw_text)`` from ``-p name:=value`` (node-name prefixed
    forms ``node:name:=value`` are kept with the prefix stripped only if it matches nothing else).
    """
    files, overrides = [], []
    in_ros = False
    i = 0
    args = list(args or [])
    while i < len(args):
        a = args[i]
        if a == '--ros-args':
            in_ros = True
        elif a == '--':
            in_ros = False
        elif in_ros and a == '--params-file' and i + 1 < len(args):
            files.append(args[i + 1])
            i += 1
        elif in_ros and a in ('-p', '--param') and i + 1 < len(args):
            text = args[i + 1]
            if ':=' in text:
                name, raw = text.split(':=', 1)
                overrides.append((name.split(':')[-1], raw))
            i += 1
        i += 1
    return files, overrides


def _node_blocks(path: Union[str, Path], node_name: str) -> Dict[str, Any]:
    """Flat parameters of the blocks of a params file that apply to ``node_name``."""
    path = Path(path)
    doc = core.load_yaml_file(path)  # ParameterError: unreadable, not UTF-8, bad YAML
    if not isinstance(doc, dict):
        found = 'an empty file' if doc is None else f'a {type(doc).__name__}'
        raise ParameterError(f'{path}: expected a mapping of node names to ros__parameters, '
                             f'found {found}')
    flat = {}
    order = sorted(doc, key=lambda k: (k not in ('/**', '/*'), str(k)))
    for key in order:
        block, shown = doc[key], loader.describe_key(key)
        if not isinstance(block, dict) or not isinstance(block.get('ros__parameters'), dict):
            raise ParameterError(f'{path}: key {shown} has no ros__parameters mapping')
        names = {node_name, ROS_NAMES.get(node_name, node_name)}
        if str(key) not in ('/**', '/*', *names, *(f'/{n}' for n in names)):
            continue
        flat.update(core.flatten_parameters(block['ros__parameters'],
                                            source=f'{path}: {shown}.ros__parameters'))
    return flat


def _parse_cli_value(name: str, raw: str) -> Any:
    """The YAML value of ``-p name:=raw``, or a ParameterError naming the option and key."""
    try:
        return core.yaml_load(raw)
    except Exception as exc:  # yaml.YAMLError
        spec = SPECS.get(name) or NODE_SPECS.get(name)
        allowed = f'; allowed: {spec.range_text()} {spec.unit}'.rstrip() if spec else ''
        raise ParameterError(f'command line -p: key {name!r}: cannot parse value {raw!r} '
                             f'({core.yaml_reason(exc)}){allowed}') from None


def load_node_values(node_name: str, args: Optional[Sequence[str]]) -> Dict[str, Any]:
    """Validated ``{name: value}`` of every parameter ``node_name`` declares.

    Defaults (defaults file + :data:`NODE_DEFAULTS`), then each ``--params-file`` in order,
    then ``-p`` overrides. Raises :class:`~hydro_ftc.core.params.ParameterError` naming the
    file, key, value and allowed range.
    """
    values = {**DEFAULTS, **NODE_DEFAULTS}
    extra = {}
    files, overrides = ros_arguments(args)
    sources = [(str(f), _node_blocks(f, node_name)) for f in files]
    sources.append(('command line -p', {n: _parse_cli_value(n, r) for n, r in overrides}))
    for source, flat in sources:
        for key, value in flat.items():
            if key in ROS_BUILTIN:
                extra[key] = value
                continue
            if key not in SPECS and key not in NODE_SPECS:
                raise ParameterError(f'{source}: key {key!r} is not a hydro_ftc parameter'
                                     f'{did_you_mean(key, [*SPECS, *NODE_SPECS])}')
            values[key] = spec_of(key).check(value, source)
    physics = {k: v for k, v in values.items() if k in SPECS}
    core.validate(physics, source=', '.join(f for f, _ in sources[:-1]) or '<defaults>')
    names = node_parameter_names(node_name)
    return {k: values[k] for k in names}


def overrides_for_node(values: Mapping[str, Any]) -> List[Parameter]:
    """``parameter_overrides`` for ``rclpy.node.Node`` (typed exactly as declared)."""
    return [Parameter(k, value=v) for k, v in values.items()]


def declare(node: Any, node_name: str, values: Mapping[str, Any]) -> None:
    """Declare every parameter of ``node_name`` on ``node`` with its descriptor.

    Defaults are the declared ones (:data:`~hydro_ftc.core.params.DEFAULTS`, no file is read);
    ``values`` (from :func:`load_node_values`, also passed to the node as overrides) become the
    current values.
    """
    writable = WRITABLE[node_name]
    for name in node_parameter_names(node_name):
        spec = spec_of(name)
        node.declare_parameter(name, spec.default,
                               descriptor(spec, read_only=name not in writable))


def current_values(node: Any, node_name: str) -> Dict[str, Any]:
    """``{name: value}`` of the node's declared hydro_ftc parameters."""
    return {n: node.get_parameter(n).value for n in node_parameter_names(node_name)}


def scenario_of(values: Mapping[str, Any], name: str = 'graph') -> core.Scenario:
    """The :class:`~hydro_ftc.core.params.Scenario` from a node's values (other groups: the
    declared defaults; no file is read)."""
    flat = {**DEFAULTS, **{k: v for k, v in values.items() if k in SPECS}}
    return core.scenario_from_values(flat, name=name, source='node parameters')


LOG_FLUSH_PERIOD_S = 0.2
"""Wall-clock period of :meth:`ParameterGuard.flush_log`."""


class ParameterGuard:
    """On-set-parameters callback: validate with the declaration and the cross-field rules.

    ``on_change(changed: dict)`` (optional) runs after a successful set with the new values of
    the changed hydro_ftc parameters (as a post-set callback, so rclpy has stored them).

    A set checks the changed values against their specs and
    :func:`~hydro_ftc.core.params.check_relations` on the node's flat values (the other groups
    at their declared defaults); it reads no file and rebuilds no scenario
    (``benchmarks/bench_params.py`` measures it). A rejected set keeps the old values and
    returns the ParameterError text as the reason.
    """

    def __init__(self, node: Any, node_name: str,
                 on_change: Optional[Callable[[Dict[str, Any]], None]] = None) -> None:
        self.node = node
        self.node_name = node_name
        self.on_change = on_change
        self.values = current_values(node, node_name)
        self._flat = {**DEFAULTS, **{k: v for k, v in self.values.items() if k in SPECS}}
        self._source = f'set parameter on /{node_name}'
        self._log_queue: List[str] = []
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)
        # rclpy's logger inspects its caller's frame (slow), so the messages of a set are
        # written from this timer, not inside the set (see log()).
        node.create_timer(LOG_FLUSH_PERIOD_S, self.flush_log,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def log(self, message: str) -> None:
        """Queue an INFO message about a parameter change; written within
        :data:`LOG_FLUSH_PERIOD_S` (wall clock) by :meth:`flush_log`, outside the set."""
        self._log_queue.append(message)

    def flush_log(self) -> None:
        """Write the queued messages (a timer calls it; call it at shutdown too)."""
        if self._log_queue:
            queued, self._log_queue = self._log_queue, []
            logger = self.node.get_logger()
            for message in queued:
                logger.info(message)

    def _on_set(self, parameters: List[Parameter]) -> SetParametersResult:
        physics = False
        new = {}
        try:
            for p in parameters:
                if p.name in SPECS or p.name in NODE_SPECS:
                    new[p.name] = spec_of(p.name).check(p.value, self._source)
                    physics = physics or p.name in SPECS
            if physics:  # cross-field rules
                check_relations({**self._flat, **new}, self._source)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_set(self, parameters: List[Parameter]) -> None:
        changed = {}
        for p in parameters:
            if p.name in self.values:
                value = spec_of(p.name).check(p.value, 'set')
                self.values[p.name] = value
                if p.name in SPECS:
                    self._flat[p.name] = value
                changed[p.name] = value
        if changed and self.on_change is not None:
            self.on_change(changed)


def startup_or_exit(node_name: str, args: Optional[Sequence[str]]) -> Dict[str, Any]:
    """:func:`load_node_values`, or print the ParameterError and exit with status 2."""
    try:
        return load_node_values(node_name, args)
    except ParameterError as exc:
        print(f'{node_name}: parameter error: {exc}', file=sys.stderr)
        raise SystemExit(2) from None


def observer_names(values: Mapping[str, Any]) -> List[str]:
    """Node names of the ``observers`` parameter."""
    return [s.strip().lstrip('/') for s in values.get('observers', '').split(',') if s.strip()]
