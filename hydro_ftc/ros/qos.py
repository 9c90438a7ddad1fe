"""QoS profiles of the node graph (the table of docs/architecture.md, "Topics"; why each was
chosen, with the measurements: docs/notes.md §4, "QoS and the hosted tools").

* Per-sample topics (state, command, plant_truth, controller_status, detector_status,
  residual): RELIABLE (the lockstep waits for every command; traces have no gaps), VOLATILE (a
  late joiner gets no burst of stale samples), KEEP_LAST: node subscriptions
  :data:`SAMPLE_SUB_DEPTH`, publishers :data:`SAMPLE_PUB_DEPTH` (what a slow observer can
  still catch up on); liveliness AUTOMATIC with the finite lease :data:`GRAPH_LEASE_S`,
  offered and requested, so a writer with the default infinite lease is never matched to a
  graph node (a reader with the default, ``ros2 topic echo``, still matches the graph's).
* ``/hydro/fault_flag``, ``/hydro/plant_failsafe``, ``/hydro/run_status``: RELIABLE,
  TRANSIENT_LOCAL, KEEP_LAST 1 both sides (latched: a late subscriber gets the current state).
* ``/clock``: KEEP_LAST 1, BEST_EFFORT, VOLATILE (rclpy's TimeSource, rclcpp's ClockQoS).
* ``/diagnostics``: RELIABLE, VOLATILE, KEEP_LAST 10 (as diagnostic_updater).
"""
from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

SAMPLE_SUB_DEPTH = 100
SAMPLE_PUB_DEPTH = 5000
GRAPH_LEASE_S = 3600
"""The liveliness lease (s) the graph's per-sample publishers offer and its subscriptions
request (module docstring): finite, so that a writer with the default infinite lease never
matches."""


def _profile(depth: int, reliability: ReliabilityPolicy = ReliabilityPolicy.RELIABLE,
             durability: DurabilityPolicy = DurabilityPolicy.VOLATILE,
             graph_lease: bool = False) -> QoSProfile:
    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                         durability=durability)
    return with_graph_lease(profile) if graph_lease else profile


def with_graph_lease(profile: QoSProfile) -> QoSProfile:
    """``profile`` with the graph's liveliness (AUTOMATIC, :data:`GRAPH_LEASE_S`), in place."""
    profile.liveliness = LivelinessPolicy.AUTOMATIC
    profile.liveliness_lease_duration = Duration(seconds=GRAPH_LEASE_S)
    return profile


def offers_graph_lease(profile: QoSProfile) -> bool:
    """Whether a publisher's offered ``profile`` can match the graph's subscriptions (its lease
    no longer than :data:`GRAPH_LEASE_S`, the request/offered rule of DDS liveliness)."""
    ns = profile.liveliness_lease_duration.nanoseconds  # 0: unspecified (infinite)
    return 0 < ns <= GRAPH_LEASE_S * 1_000_000_000


SAMPLE_PUB = _profile(SAMPLE_PUB_DEPTH, graph_lease=True)
"""Publishers of per-sample topics."""
SAMPLE_SUB = _profile(SAMPLE_SUB_DEPTH, graph_lease=True)
"""Node subscriptions of per-sample topics."""
OBSERVER_SUB = _profile(SAMPLE_PUB_DEPTH, graph_lease=True)
"""Subscriptions of observers that must not lose anything (tests, benchmark, recorder-like)."""
LATCHED = _profile(1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Latched state topics (run status, fault flag, plant fail-safe), publishers and subscribers."""
CLOCK = _profile(1, reliability=ReliabilityPolicy.BEST_EFFORT)
"""``/clock`` (publisher; the rclpy TimeSource subscribes with the same)."""
DIAGNOSTICS = _profile(10)
"""``/diagnostics``."""
