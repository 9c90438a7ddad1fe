"""The one sample schema: topic names, record types and their fields (no ROS import).

Every per-sample quantity of a run is named exactly once, here, as a field of a record's
NamedTuple class (:class:`StateRecord`, ...: its fields in order, SI units in the names, every
value a float; its docstring the description); a :class:`RecordType` adds the topic and
whether it travels batched. From these classes everything else is derived: the fields of each
record type, the message layouts (``hydro_ftc.ros.messages``), the simulator's trace and the
bag join (:data:`TRACE_FIELDS`, :data:`TRACE_SOURCES`), the docs table
(``hydro_ftc.docs_tables``); the engine passes the classes' instances around - so no code reads
a field by position.

Per-sample data travel as ``std_msgs/Float64MultiArray`` with a self-describing layout, one of
two (``hydro_ftc.ros.messages`` packs and unpacks both):

* 1-row, one message per sample (:data:`STATE`, :data:`COMMAND`, :data:`DETECTOR_STATUS`):
  ``layout.dim[0].label`` is the comma-separated list of field names below, ``size`` the
  number of fields F, ``stride`` the same; ``data_offset`` is the run token (below).
* batched (:data:`BATCHED_TOPICS`: :data:`PLANT_TRUTH`, :data:`CONTROLLER_STATUS`), one
  message per ``batch`` samples (graph parameter, default :data:`DEFAULT_BATCH`; the last
  message of a run holds the remaining rows): ``dim[0]`` = label ``sample``, size = rows in
  this message, stride = rows*F; ``dim[1]`` = label the comma-separated field names, size =
  stride = F; ``data`` row-major. These two topics are off the lockstep critical path and no
  node consumes them per sample; batching saves ~90 % of their DDS deliveries.

``layout.data_offset`` of both layouts is not an offset (the data always start at ``data[0]``)
but the **run token** of the graph's own messages: 32 bits of the plant's ``run_id``
(:func:`hydro_ftc.core.traffic.run_token`; 0 = none, what offline tools and bags recorded
before it write). Every receiver of the graph uses only messages of the run it follows (issue
14, docs/security.md).

In every row fields 0 and 1 are the sample index ``sample`` (k, counting from 0) and the sample
time ``t_s`` (simulated seconds, t_k = k T), so a bag can be checked for gaps and order either
way. Booleans (``i_m``, ``raw_violation``, ``ftc_active``, ``failsafe``) are 0.0 / 1.0.
"""
from __future__ import annotations

import json
from typing import Any, Dict, NamedTuple, Sequence, Tuple, get_type_hints

KEY_FIELDS = ('sample', 't_s')
"""The join key every record starts with."""


class RecordType:
    """One per-sample record on the wire: ``name``, ``topic``, ``batched`` and its ``record``
    class, the one declaration of its fields (a NamedTuple of floats, the key fields first,
    its docstring the description ``doc``); ``fields`` are that class's fields in order;
    ``index(name)`` the position of a field (KeyError listing the fields otherwise).

    Raises ValueError naming the record when the class does not start with :data:`KEY_FIELDS`
    or has a field that is not a float (the layouts carry float64 only).
    """

    def __init__(self, name: str, topic: str, record: Any, batched: bool = False) -> None:
        fields = tuple(record._fields)
        if fields[:2] != KEY_FIELDS:
            raise ValueError(f'{name}: fields must start with {KEY_FIELDS}, not {fields[:2]}')
        kinds = get_type_hints(record)
        wrong = [f for f in fields if kinds.get(f) is not float]
        if wrong:
            kind = getattr(kinds.get(wrong[0]), '__name__', kinds.get(wrong[0]))
            raise ValueError(f'{name}: field {wrong[0]!r} is {kind}; every field is a float '
                             '(booleans 0.0 / 1.0)')
        self.name = name
        self.topic = topic
        self.record = record
        self.fields: Tuple[str, ...] = fields
        self.doc = ' '.join((record.__doc__ or '').split())
        self.batched = batched

    def index(self, field: str) -> int:
        """Position of ``field`` (raises KeyError with the allowed names)."""
        return field_index(self.fields, field)

    @property
    def values_fields(self) -> Tuple[str, ...]:
        """The fields after the key (``sample``, ``t_s``)."""
        return self.fields[len(KEY_FIELDS):]

    def __repr__(self) -> str:
        return f'RecordType({self.name!r}, {self.topic!r})'


class StateRecord(NamedTuple):
    """Measured plant state x_k at sample k (plant -> controller, detector), and the sample of
    the controller command the plant held over the preceding period [t_k-1, t_k): k-1 in the
    closed loop of the design, older when the command came late, -1 when none was held (k = 0,
    the command watchdog's fail-safe) - the detector's evidence for "no decision"."""

    sample: float
    t_s: float
    y_m: float
    v_mps: float
    a_mps2: float
    p1_pa: float
    p2_pa: float
    xv_a: float
    held_command_sample: float


STATE_RECORD = RecordType('state', '/hydro/state', StateRecord)


class CommandRecord(NamedTuple):
    """Valve command u_k (saturated) computed from the state of sample k (controller -> plant)."""

    sample: float
    t_s: float
    u_v: float


COMMAND_RECORD = RecordType('command', '/hydro/command', CommandRecord)


class DetectorStatusRecord(NamedTuple):
    """Detector at sample k: V3 (39), Vr (42), flag I_m (45), residual r (46), bare V3 > Vr,
    whether the sample was "no decision" (outside the loop's design envelope or in the hold-off
    after it), and the isolated fault class (code = index of hydro_ftc.core.isolation.CLASSES,
    0 = none; its evidence is on /hydro/fault_class)."""

    sample: float
    t_s: float
    v3: float
    vr: float
    i_m: float
    residual: float
    raw_violation: float
    no_decision: float
    fault_class: float


DETECTOR_STATUS_RECORD = RecordType('detector_status', '/hydro/detector_status',
                                    DetectorStatusRecord)


class ControllerStatusRecord(NamedTuple):
    """Controller internals at sample k: reference x_1d(t_k), estimate of C_t (47) and its leak
    flow, errors z1..z3 (24)-(26), u of (34) before saturation, adaptation active."""

    sample: float
    t_s: float
    y_ref_m: float
    theta_hat: float
    leak_lpm_est: float
    z1_m: float
    z2_mps: float
    z3_n: float
    u_unsat_v: float
    ftc_active: float


CONTROLLER_STATUS_RECORD = RecordType('controller_status', '/hydro/controller_status',
                                      ControllerStatusRecord, batched=True)


class PlantTruthRecord(NamedTuple):
    """Ground truth at sample k as the plant applied it: total leak q_leak (11) and its fault
    part eta C_t sqrt|P_L| sgn P_L in L/min, the fault C_t, mu and onset T_f in force (a live
    injection records the onset the plant applied), eta (12), the valve input actually held
    over the preceding period [t_k-1, t_k) (0 for k = 0) and whether that input was the command
    watchdog's fail-safe command (1.0) or the controller's (0.0); and the true position,
    velocity and pressures (what /hydro/state carries is the measurement,
    :mod:`hydro_ftc.core.sensors`); the external leak flows out of chamber 1 / 2 in L/min and
    the other fault classes in force (issue 17, :mod:`hydro_ftc.core.plant`; their onset is
    t_f_s and their profile eta too)."""

    sample: float
    t_s: float
    q_leak_lpm: float
    fault_leak_lpm: float
    ct_true: float
    mu_true: float
    t_f_s: float
    eta: float
    u_applied_v: float
    failsafe: float
    y_true_m: float
    v_true_mps: float
    p1_true_pa: float
    p2_true_pa: float
    ext_leak_a_lpm: float
    ext_leak_b_lpm: float
    ext_leak_a_ct: float
    ext_leak_b_ct: float
    supply_drop_pa: float
    p1_bias_pa: float
    p2_bias_pa: float
    friction_scale: float
    valve_gain_scale: float


PLANT_TRUTH_RECORD = RecordType('plant_truth', '/hydro/plant_truth', PlantTruthRecord,
                                batched=True)


RECORDS = (STATE_RECORD, COMMAND_RECORD, CONTROLLER_STATUS_RECORD, DETECTOR_STATUS_RECORD,
           PLANT_TRUTH_RECORD)
"""Every per-sample record type, in trace order."""
RECORD_BY_TOPIC: Dict[str, RecordType] = {r.topic: r for r in RECORDS}

LOG_TOPICS: Dict[str, RecordType] = {
    '/hydro/log/' + r.name: r for r in RECORDS if not r.batched}
"""Lockstep only: the recorder's batched copy of each 1-row record (``/hydro/log/state``,
``/hydro/log/command``, ``/hydro/log/detector_status``; batched layout, every ``batch``
samples + the rest at the end). The per-sample topic then reaches only the loop's nodes (and
observers that want it), the recorder one message per ``batch`` samples; the recorder writes
each row into the bag as the 1-row message of the record's own topic - the bytes the node
publishes there - dated t_k (``hydro_ftc.ros.recorder_node``), so a bag is the same either way."""
LOG_TOPIC_OF: Dict[str, str] = {r.topic: log for log, r in LOG_TOPICS.items()}
"""record topic -> its log topic (the 1-row records only)."""

STATE = STATE_RECORD.topic
STATE_FIELDS = STATE_RECORD.fields
COMMAND = COMMAND_RECORD.topic
COMMAND_FIELDS = COMMAND_RECORD.fields
CONTROLLER_STATUS = CONTROLLER_STATUS_RECORD.topic
CONTROLLER_STATUS_FIELDS = CONTROLLER_STATUS_RECORD.fields
DETECTOR_STATUS = DETECTOR_STATUS_RECORD.topic
DETECTOR_STATUS_FIELDS = DETECTOR_STATUS_RECORD.fields
PLANT_TRUTH = PLANT_TRUTH_RECORD.topic
PLANT_TRUTH_FIELDS = PLANT_TRUTH_RECORD.fields

TRACE_FIELDS = KEY_FIELDS + tuple(f for r in RECORDS for f in r.values_fields)
"""Fields of a run's trace (dict of arrays, one entry per sample): the key, then every value
field of :data:`RECORDS` in order. The simulator builds it, the bag join rebuilds it."""
TRACE_SOURCES: Dict[str, Tuple[RecordType, str]] = {
    f: (r, f) for r in RECORDS for f in r.values_fields}
"""trace field -> (record type, field) it comes from."""
if len(TRACE_SOURCES) != len(TRACE_FIELDS) - len(KEY_FIELDS):
    raise RuntimeError('a field name appears in two record types')

FAULT_FLAG = '/hydro/fault_flag'
"""I_m (45) as std_msgs/Bool, published on change (and once at start), latched: reliable,
transient local, depth 1 - a late subscriber gets the current flag and nothing else."""

FAULT_CLASS = '/hydro/fault_class'
"""The isolation decision (:mod:`hydro_ftc.core.isolation`) as std_msgs/String holding one JSON
object (``class``, ``t_s`` of the decision, ``run_id`` of the run the detector follows,
``confidence``, ``fault_size`` and the ``evidence`` of
:func:`~hydro_ftc.core.isolation.evidence`), published at the first sample and on every change of
the class, latched like /hydro/fault_flag (reliable, transient local, depth 1)."""

RESIDUAL = '/hydro/residual'
"""r(t) (46) as std_msgs/Float64, every sample."""

PLANT_FAILSAFE = '/hydro/plant_failsafe'
"""std_msgs/Bool, latched: True while the plant's command watchdog holds the fail-safe valve
command (no valid command for ``plant.command_timeout_s``)."""

RUN_CONFIG = '/hydro/run_config'
"""std_msgs/String (YAML, :mod:`hydro_ftc.core.run_config`): each node's hydro_ftc parameters,
latched (reliable, transient local, depth 1 per node), at start and after every change - so
that any recorder stores the run's parameters in the bag."""

PER_SAMPLE_TOPICS = frozenset({r.topic for r in RECORDS} | set(LOG_TOPICS) | {RESIDUAL})
"""The topics published every sample (or batch of samples): the records, their lockstep log
copies and r(t) - the ones whose writers offer, and readers request, the graph's liveliness
lease (hydro_ftc.ros.qos, docs/security.md)."""

BATCHED_TOPICS = tuple(r.topic for r in RECORDS if r.batched)
"""Topics published in batches of ``batch`` rows (the batched layout above; lockstep: at least
100, :func:`hydro_ftc.ros.record_log.batch_rows`)."""
DEFAULT_BATCH = 10
"""Default rows per message of :data:`BATCHED_TOPICS` (graph parameter ``batch``)."""

CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'

RUN_STATUS = '/hydro/run_status'
"""Run state published by the plant: std_msgs/String holding a JSON object; reliable, transient
local, depth 1 (latched, like :data:`FAULT_FLAG`).

``{"state": one of RUN_STATES, "run_id": ..., "sample": k, "n_samples": n, "t_s": t,
"mode": ...}``; ``done``/``aborted`` also carry ``last_sample`` (the last sample integrated) and
the plant's run summary. ``run_id`` is drawn by the plant when it starts (random, 128 bit, hex);
controller and detector follow the run whose ``running`` they saw and end it only on a
``done``/``aborted`` of that run id from a publisher of the graph
(:class:`hydro_ftc.core.traffic.RunAnnouncements`), once they have processed ``last_sample`` (or
after a short grace period); the launcher stops when the plant has exited.
"""
RUN_STATES = ('waiting', 'running', 'done', 'aborted')
"""Values of ``state`` in :data:`RUN_STATUS` (``invalid`` is what a reader makes of non-JSON)."""


def run_status_json(state: str, **fields: Any) -> str:
    """The JSON text of a :data:`RUN_STATUS` message."""
    return json.dumps({'state': state, **fields}, sort_keys=True)


def parse_run_status(text: str) -> dict[str, Any]:
    """The dict of a :data:`RUN_STATUS` message's text (``{'state': 'invalid', 'text': ...}``
    if it is not a JSON object).

    >>> parse_run_status(run_status_json('done', last_sample=9))
    {'last_sample': 9, 'state': 'done'}
    >>> parse_run_status('[1]')
    {'state': 'invalid', 'text': '[1]'}
    """
    try:
        out = json.loads(text)
    except ValueError:
        return {'state': 'invalid', 'text': text}
    return out if isinstance(out, dict) else {'state': 'invalid', 'text': text}

GRAPH_PUBLISHERS = {
    STATE: frozenset({'plant'}),
    COMMAND: frozenset({'controller'}),
    DETECTOR_STATUS: frozenset({'detector'}),
    RUN_STATUS: frozenset({'plant'}),
    RUN_CONFIG: frozenset({'plant', 'controller', 'detector'}),
    FAULT_FLAG: frozenset({'detector'}),
    FAULT_CLASS: frozenset({'detector'}),
}
"""The one table of who may publish each topic a graph node or ``hydro-ftc analyze`` reads (by
node name): any other publisher is a stray (``hydro_ftc.ros.traffic_watch.TrafficWatch``; the
run is contaminated). The latched ones (run status, run config, fault flag and class) are watched by
the plant, the authority of the run; each loop node watches its own inputs."""
RUN_ID_TOPIC_PREFIX = '/hydro/run_id/r'
"""The plant creates a publisher on ``RUN_ID_TOPIC_PREFIX + run_id`` (it never sends on it): the
ROS graph then says by node name which run the graph's ``/plant`` announces - a message does not
say who sent it, so a replayed or leftover run status is told from the plant's this way
(:class:`hydro_ftc.core.traffic.RunAnnouncements`, issue 27 case 8)."""
LATCHED_READ_TOPICS = (RUN_STATUS, RUN_CONFIG, FAULT_FLAG, FAULT_CLASS)
"""The latched topics of :data:`GRAPH_PUBLISHERS`: a leftover tool's transient-local message on
one of them reaches every later subscriber (issue 27, cases 6-7)."""


def field_index(fields: Sequence[str], name: str) -> int:
    """Index of ``name`` in a field tuple (raises KeyError with the allowed names)."""
    try:
        return fields.index(name)
    except ValueError:
        raise KeyError(f'{name!r} is not a field; fields are {", ".join(fields)}') from None
