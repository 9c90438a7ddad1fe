"""The run's parameters as a message, so that a bag carries what its analysis needs (no ROS).

Every graph node (plant, controller, detector) publishes its hydro_ftc parameters on
:data:`hydro_ftc.core.topics.RUN_CONFIG` (``std_msgs/String``, reliable, transient local,
depth 1: latched) when it starts and after every accepted parameter change. The text is JSON
(also valid YAML; JSON because encoding it takes microseconds, so a live ``param set`` on the
plant does not stall its 1 kHz loop)::

    {"format": "hydro_ftc/run_config/1", "node": "plant", "run_id": "3f2a...",
     "parameters": {"plant.m_kg": 40.0, ..., "mode": "realtime", "continuous": true}}

``run_id`` is the run the node belongs to (the plant's own; controller and detector publish
again with it once they follow a run; absent before that and in bags recorded before issue 27):
the analysis keeps only the messages of the bag's run, so a leftover tool's latched message
(another id, or none) never gives a run its parameters.

Any recorder that records the topic - ``hydro-ftc run``'s, the launch file's, a plain
``ros2 bag record -a`` (rosbag2 requests transient local when every publisher offers it) -
stores the parameters in the bag itself. :func:`merge_configs` rebuilds the run's flat
parameter dict from the first message of each node (the values the run started with; each
node declares only its own groups, the fault lives only in the plant). The analysis
(:mod:`hydro_ftc.analysis.trace_from_bag`) prefers these values to a ``params.yaml`` found
next to the bag and says so when the two disagree.
"""
from __future__ import annotations

from typing import Dict, Iterable, List, Optional, Tuple

import json

from .params import SPECS

FORMAT = 'hydro_ftc/run_config/1'
NODES = ('plant', 'controller', 'detector')
GRAPH_KEYS = ('mode', 'continuous', 'observers', 'batch')
"""Graph (non-SPECS) parameters carried along: how the run was driven."""


class RunConfigError(ValueError):
    """A run-config message that is not one (its text says why)."""


def encode_run_config(node: str, values: Dict[str, object], run_id: Optional[str] = None
                      ) -> str:
    """JSON text of the message of ``node`` with its parameter ``values`` (SPECS + graph) and,
    if known, the ``run_id`` of its run."""
    params = {k: v for k, v in values.items() if k in SPECS or k in GRAPH_KEYS}
    doc: Dict[str, object] = {'format': FORMAT, 'node': node}
    if run_id:
        doc['run_id'] = run_id
    doc['parameters'] = params
    return json.dumps(doc)


def run_config_run_id(text: str) -> Optional[str]:
    """The ``run_id`` of a run-config message's text (None: none, or not a run config)."""
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError):
        return None
    run_id = doc.get('run_id') if isinstance(doc, dict) else None
    return run_id if isinstance(run_id, str) and run_id else None


def decode_run_config(text: str) -> Tuple[str, Dict[str, object]]:
    """(node name, parameters) of a message's text; :class:`RunConfigError` if malformed.

    Only known keys are kept (SPECS keys and :data:`GRAPH_KEYS`); their values are checked
    later by the scenario validation. Its run: :func:`run_config_run_id`.
    """
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise RunConfigError(f'not JSON ({exc})') from None
    if not isinstance(doc, dict) or doc.get('format') != FORMAT:
        raise RunConfigError(f'not a {FORMAT} document')
    node, params = doc.get('node'), doc.get('parameters')
    if not isinstance(node, str) or not isinstance(params, dict):
        raise RunConfigError('needs a node name and a parameters mapping')
    return node, {k: v for k, v in params.items()
                  if isinstance(k, str) and (k in SPECS or k in GRAPH_KEYS)}


def merge_configs(messages: Iterable[Tuple[str, Dict[str, object]]]
                  ) -> Tuple[Dict[str, object], Dict[str, object], List[str], List[str]]:
    """(flat SPECS values, graph values, node names, later changes) of decoded messages.

    The first message of each node counts (the start of the run); a later one that differs
    is listed in ``changes`` as ``"node: key a -> b"`` (a live ``param set``). Where two nodes
    give one key (``plant.*``, ``sim.*``), the plant's value wins, then the controller's.
    """
    first: Dict[str, Dict[str, object]] = {}
    changes: List[str] = []
    for node, params in messages:
        if node not in first:
            first[node] = params
            continue
        for key, value in params.items():
            old = first[node].get(key)
            text = f'{node}: {key} {old!r} -> {value!r}'
            if value != old and text not in changes:
                changes.append(text)
    flat: Dict[str, object] = {}
    graph: Dict[str, object] = {}
    order = [n for n in first if n not in NODES] + [n for n in reversed(NODES) if n in first]
    for node in order:   # ..., detector, controller, plant: the plant's value is applied last
        for key, value in first[node].items():
            (flat if key in SPECS else graph)[key] = value
    return flat, graph, sorted(first), changes
