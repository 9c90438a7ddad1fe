"""The graph nodes' parameters without ROS: which of the one declaration
(:data:`~hydro_ftc.core.params.SPECS`, :data:`~hydro_ftc.core.params.NODE_SPECS`) each node
declares, and its start-up values validated *before* ROS sees them (:func:`load_node_values`:
every ``--params-file`` once, blocks ``/**``, ``/*``, ``/<node>``, ``<node>``, and every
``-p``; unknown keys with the "did you mean" hint, bad values with the
:class:`~hydro_ftc.core.params.ParameterError` text, the cross-field rules). The ROS side (the
descriptors, the declaration, the checks of a live set): ``hydro_ftc/ros/params.py``.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

from . import loader
from . import params as core
from .params import DEFAULTS, NODE_DEFAULTS, NODE_SPECS, SPECS, ParameterError, did_you_mean, \
    spec_of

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

def node_parameter_names(node_name: str) -> List[str]:
    """SPECS names (in SPECS order) and NODE_SPECS names declared by ``node_name``."""
    groups = NODE_GROUPS[node_name]
    return [k for k in SPECS if k.split('.')[0] in groups] + [
        k for k in NODE_SPECS if node_name == 'adapter' or not k.startswith(ADAPTER_ONLY)]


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


def scenario_of(values: Mapping[str, Any], name: str = 'graph') -> core.Scenario:
    """The :class:`~hydro_ftc.core.params.Scenario` from a node's values (other groups: the
    declared defaults; no file is read)."""
    flat = {**DEFAULTS, **{k: v for k, v in values.items() if k in SPECS}}
    return core.scenario_from_values(flat, name=name, source='node parameters')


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
