"""ROS 2 parameters of the graph nodes, derived from the one declaration in
:mod:`hydro_ftc.core.params` (:data:`~hydro_ftc.core.params.SPECS`, physics and run, and
:data:`~hydro_ftc.core.params.NODE_SPECS`, graph-node settings): a ``ParameterDescriptor`` per
spec (description with unit and range, ``FloatingPointRange``/``IntegerRange`` where both
bounds are finite, ``read_only`` unless ``live``), the declared default.

The start-up values come validated from :mod:`hydro_ftc.core.node_params` (no ROS) and are
handed to the node as ``parameter_overrides``. At run time :class:`ParameterGuard` checks each
set with its spec and the cross-field rules (rclpy itself rejects values outside a finite
descriptor range, naming key and range); a rejected set keeps the old value.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Dict, List, Mapping, Optional

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter

from ..core.node_params import WRITABLE, node_parameter_names
from ..core.params import DEFAULTS, NODE_SPECS, SPECS, ParameterError, Spec, check_relations, \
    spec_of

_TYPES = {'float': ParameterType.PARAMETER_DOUBLE, 'int': ParameterType.PARAMETER_INTEGER,
          'bool': ParameterType.PARAMETER_BOOL, 'str': ParameterType.PARAMETER_STRING}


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
