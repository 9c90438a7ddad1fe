"""ROS 2 parameters of the graph nodes, declared from :data:`hydro_ftc.core.params.SPECS`.

Every SPECS parameter a node uses is declared with a ``ParameterDescriptor`` built from its
spec (description with unit and allowed range; ``FloatingPointRange``/``IntegerRange`` where
both bounds are finite; ``read_only`` unless changing it mid-run is meaningful), its default
taken from :func:`hydro_ftc.core.params.defaults_file`.

Parameter files. Start-up is validated *before* ROS sees the values: :func:`load_node_values`
reads every ``--params-file`` of the command line (blocks ``/**``, ``/*``, ``/<node>`` and
``<node>``) and every ``-p name:=value``, rejects unknown keys and bad values with the
:class:`~hydro_ftc.core.params.ParameterError` text (file, key, value, allowed range), applies the
cross-field rules, and hands the converted values to the Node as ``parameter_overrides``
(so that ``plant.m_kg: 40`` - a YAML int - is accepted for a float, as
:func:`hydro_ftc.core.params.load_scenario` accepts it).

At run time an on-set-parameters callback checks each new value with ``SPECS[name].check``
and the cross-field rules and rejects with the ParameterError text as reason (the old value
stays). Values outside a finite descriptor range are rejected by rclpy itself before the
callback runs, with rclpy's reason (``Parameter fault.ct out of range Min: 0.0, Max: 0.001,
value: -1.0``), which also names the key and the range.

Graph parameters that are not physics (not in SPECS) are in :data:`NODE_SPECS`: ``mode``,
``observers``, ``startup_timeout_s``, ``diagnostics_rate_hz``, ``rt_priority``,
``rt_cpu_latency_us``, ``batch``.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.parameter import Parameter

from ..core import params as core
from ..core.params import SPECS, ParameterError, Spec
from ..core.topics import DEFAULT_BATCH

NODE_SPECS = {s.name: s for s in [
    Spec('mode', 'str', choices=('lockstep', 'realtime'), description=(
        'lockstep: the plant waits for the command of every sample (simulated time, as fast '
        'as possible, deterministic); realtime: the plant ticks from a 1/T wall-clock timer')),
    Spec('observers', 'str', description=(
        'comma-separated node names (e.g. recorder) that must be subscribed to every '
        'per-sample output topic before a node starts its part of the run; "" = none')),
    Spec('startup_timeout_s', 'float', 0.0, 3600.0, lo_open=True, unit='s', description=(
        'give up (exit 1) if the graph is not connected within this time')),
    Spec('diagnostics_rate_hz', 'float', 0.0, 100.0, lo_open=True, unit='Hz', description=(
        '/diagnostics rate (detector: per simulated second in lockstep; plant: wall clock)')),
    Spec('rt_priority', 'int', 0, 99, description=(
        'realtime mode: SCHED_FIFO priority tried at start-up (0 = do not try)')),
    Spec('rt_cpu_latency_us', 'int', -1, 1_000_000, unit='us', description=(
        'realtime mode: hold a PM QoS CPU wake-up latency request (/dev/cpu_dma_latency) of '
        'this many microseconds while the node runs, so that idle CPUs do not halt (in a VM '
        'a halted vCPU took 0.1-3 ms to wake for a 1 ms tick); -1 = no request')),
    Spec('batch', 'int', 1, 1000, description=(
        'rows per message of /hydro/plant_truth (plant) and /hydro/controller_status '
        '(controller); the last message of a run holds the remaining rows')),
    Spec('continuous', 'bool', description=(
        'true: run until stopped (Ctrl-C), ignoring sim.duration_s (the paper trajectory is '
        'periodic); false: end the run after sim.duration_s (hydro-ftc run sets false)')),
    Spec('command_timeout_s', 'float', 0.0, 10.0, lo_open=True, unit='s', description=(
        'plant, realtime: when the controller has answered none of the samples published '
        'over this long, the command watchdog applies the fail-safe valve command (ERROR on '
        '/diagnostics, /hydro/plant_failsafe true) until valid commands resume')),
    Spec('failsafe', 'str', choices=('zero', 'hold'), description=(
        'plant fail-safe valve command: zero = 0 V (spool centred); hold = proportional '
        'position hold at the position where the watchdog tripped')),
    Spec('failsafe_hold_gain_vpm', 'float', 0.0, 1.0e6, lo_open=True, unit='V/m',
         description='plant, failsafe = hold: proportional gain of the position hold'),
    Spec('lockstep_timeout_s', 'float', 0.0, 3600.0, lo_open=True, unit='s', description=(
        'lockstep: end the run with an error (exit 1) when a sample stalls this long (no '
        'command from the controller, or no state from the plant)')),
    Spec('max_rtf', 'float', 0.0, 1000.0, description=(
        'lockstep: at most this many simulated seconds per wall second (e.g. 1.0 so that an '
        'outside `ros2 bag record` keeps up); 0 = as fast as possible')),
    Spec('stale_after_s', 'float', 0.0, 3600.0, lo_open=True, unit='s', description=(
        'controller/detector: /diagnostics STALE when no state arrived for this long while a '
        'run is on')),
]}
NODE_DEFAULTS = {'mode': 'realtime', 'observers': '', 'startup_timeout_s': 60.0,
                 'diagnostics_rate_hz': 4.0, 'rt_priority': 10, 'rt_cpu_latency_us': 0,
                 'batch': DEFAULT_BATCH, 'continuous': True, 'command_timeout_s': 0.02,
                 'failsafe': 'zero', 'failsafe_hold_gain_vpm': 500.0,
                 'lockstep_timeout_s': 10.0, 'max_rtf': 0.0, 'stale_after_s': 0.5}

ROS_BUILTIN = ('use_sim_time', 'start_type_description_service')
"""Parameters rclpy declares itself; allowed in files, not validated here."""

NODE_GROUPS = {
    'plant': ('plant', 'fault', 'sensor', 'sim'),
    'controller': ('plant', 'design', 'trajectory', 'mismatch', 'sim'),
    'detector': ('plant', 'design', 'detector', 'trajectory', 'mismatch', 'sim'),
}
"""SPECS groups each node declares (the fault lives only in the plant)."""

WRITABLE = {
    'plant': {'fault.ct', 'fault.mu', 'fault.t_f_s'},
    'controller': set(),
    'detector': {'detector.persistence_s', 'detector.latch', 'detector.warn_ratio',
                 'detector.gap_holdoff_s'},
}
"""Parameters that may change while running (all others are read_only)."""

_TYPES = {'float': ParameterType.PARAMETER_DOUBLE, 'int': ParameterType.PARAMETER_INTEGER,
          'bool': ParameterType.PARAMETER_BOOL, 'str': ParameterType.PARAMETER_STRING}


def node_parameter_names(node_name):
    """SPECS names (in SPECS order) and NODE_SPECS names declared by ``node_name``."""
    groups = NODE_GROUPS[node_name]
    return [k for k in SPECS if k.split('.')[0] in groups] + list(NODE_SPECS)


def descriptor(spec, read_only):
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


def _spec(name):
    return SPECS.get(name) or NODE_SPECS[name]


# --- start-up: parameter files and -p overrides ------------------------------------------

def ros_arguments(args):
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


def _node_blocks(path, node_name):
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
        block = doc[key]
        if not isinstance(block, dict) or not isinstance(block.get('ros__parameters'), dict):
            raise ParameterError(f'{path}: key {key!r} has no ros__parameters mapping')
        if str(key) not in ('/**', '/*', f'/{node_name}', node_name):
            continue
        flat.update(core._flatten(block['ros__parameters'],
                                  source=f'{path}: {key!r}.ros__parameters'))
    return flat


def _parse_cli_value(name, raw):
    """The YAML value of ``-p name:=raw``, or a ParameterError naming the option and key."""
    try:
        return core.yaml_load(raw)
    except Exception as exc:  # yaml.YAMLError
        spec = SPECS.get(name) or NODE_SPECS.get(name)
        allowed = f'; allowed: {spec.range_text()} {spec.unit}'.rstrip() if spec else ''
        raise ParameterError(f'command line -p: key {name!r}: cannot parse value {raw!r} '
                             f'({core._yaml_reason(exc)}){allowed}') from None


def load_node_values(node_name, args):
    """Validated ``{name: value}`` of every parameter ``node_name`` declares.

    Defaults (defaults file + :data:`NODE_DEFAULTS`), then each ``--params-file`` in order,
    then ``-p`` overrides. Raises :class:`~hydro_ftc.core.params.ParameterError` naming the
    file, key, value and allowed range.
    """
    values = core.read_ros_parameters(core.defaults_file())
    values.update(NODE_DEFAULTS)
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
                close = [k for k in SPECS if k.split('.')[-1] == key.split('.')[-1]]
                hint = f'; did you mean {close[0]!r}?' if close else ''
                raise ParameterError(f'{source}: key {key!r} is not a hydro_ftc parameter{hint}')
            values[key] = _spec(key).check(value, source)
    physics = {k: v for k, v in values.items() if k in SPECS}
    core.validate(physics, source=', '.join(f for f, _ in sources[:-1]) or '<defaults>')
    names = node_parameter_names(node_name)
    return {k: values[k] for k in names}


def overrides_for_node(values):
    """``parameter_overrides`` for ``rclpy.node.Node`` (typed exactly as declared)."""
    return [Parameter(k, value=v) for k, v in values.items()]


def declare(node, node_name, values):
    """Declare every parameter of ``node_name`` on ``node`` with its descriptor.

    Defaults come from the defaults file; ``values`` (from :func:`load_node_values`, also
    passed to the node as overrides) become the current values.
    """
    defaults = core.read_ros_parameters(core.defaults_file())
    defaults.update(NODE_DEFAULTS)
    writable = WRITABLE[node_name]
    for name in node_parameter_names(node_name):
        spec = _spec(name)
        default = spec.check(defaults[name], str(core.defaults_file()))
        node.declare_parameter(name, default, descriptor(spec, read_only=name not in writable))


def current_values(node, node_name):
    """``{name: value}`` of the node's declared hydro_ftc parameters."""
    return {n: node.get_parameter(n).value for n in node_parameter_names(node_name)}


def scenario_of(values, name='graph'):
    """The :class:`~hydro_ftc.core.params.Scenario` from a node's values (other
    groups: defaults)."""
    flat = core.read_ros_parameters(core.defaults_file())
    flat.update({k: v for k, v in values.items() if k in SPECS})
    return core.scenario_from_values(flat, name=name, source='node parameters')


class ParameterGuard:
    """On-set-parameters callback: validate with SPECS and the cross-field rules.

    ``on_change(changed: dict)`` (optional) runs after a successful set with the new values of
    the changed hydro_ftc parameters (as a post-set callback, so rclpy has stored them).
    """

    def __init__(self, node, node_name, on_change=None):
        self.node = node
        self.node_name = node_name
        self.on_change = on_change
        self.values = current_values(node, node_name)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def _on_set(self, parameters):
        new = dict(self.values)
        try:
            for p in parameters:
                if p.name in SPECS or p.name in NODE_SPECS:
                    new[p.name] = _spec(p.name).check(
                        p.value, f'set parameter on /{self.node_name}')
            scenario_of(new)  # cross-field rules
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_set(self, parameters):
        changed = {}
        for p in parameters:
            if p.name in self.values:
                value = _spec(p.name).check(p.value, 'set')
                self.values[p.name] = value
                changed[p.name] = value
        if changed and self.on_change is not None:
            self.on_change(changed)


def startup_or_exit(node_name, args):
    """:func:`load_node_values`, or print the ParameterError and exit with status 2."""
    try:
        return load_node_values(node_name, args)
    except ParameterError as exc:
        print(f'{node_name}: parameter error: {exc}', file=sys.stderr)
        raise SystemExit(2) from None


def observer_names(values):
    """Node names of the ``observers`` parameter."""
    return [s.strip().lstrip('/') for s in values.get('observers', '').split(',') if s.strip()]
