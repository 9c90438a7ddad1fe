"""QoS profiles of the node graph, chosen on purpose (docs/notes.md §1 has the measurements).

* Per-sample topics (``/hydro/state``, ``/hydro/command``, ``/hydro/plant_truth``,
  ``/hydro/controller_status``, ``/hydro/detector_status``, ``/hydro/residual``):
  RELIABLE, VOLATILE, KEEP_LAST.

  - RELIABLE: the lockstep protocol waits for every command; a lost sample would deadlock it,
    and analysis needs gap-free traces.
  - VOLATILE: a late joiner must not receive a burst of stale samples (the sample index makes
    a trace self-checking anyway).
  - Subscriptions of the nodes: depth :data:`SAMPLE_SUB_DEPTH` = 100. Loss came from queue
    depth, not reliability: KEEP_LAST 10 dropped messages whenever a reader stalled > 10 ms.
  - Publishers: depth :data:`SAMPLE_PUB_DEPTH` = 5000. A reliable KEEP_LAST writer drops its
    oldest unacknowledged samples when its history is full, so the writer's history bounds what a
    slow *observer* (the recorder pausing up to ~85 ms on an MCAP chunk flush, at up to a few
    thousand samples/s in lockstep) can still catch up on. 5000 small samples cost ~1 MB; at
    1000 a 30 s recorded run lost a block of 99 samples.
* Liveliness of the per-sample topics: AUTOMATIC with a finite lease,
  :data:`GRAPH_LEASE_S` (1 h), offered by the graph's publishers and *requested* by the
  graph's subscriptions (the nodes, the recorder's stray-evidence subscriptions, the
  observers). DDS matches a reader only with a writer whose lease is no longer than the one
  requested (request/offered rule), so a writer with the ROS default - an infinite lease:
  ``ros2 topic pub``, a node with default QoS, ``ros2 bag play`` of a bag whose publishers
  offered the default, ``hydro-ftc replay --publish`` of a bag recorded before the lease - is
  never matched: none of its messages is sent to a node of the graph, whatever their size
  (issue 14, case 5: the transfer of a large stray cost the realtime loop samples even where
  no node decoded it). rclpy logs "offering incompatible QoS ... LIVELINESS" once per such
  writer, and the graph API still names it (a contaminated run, docs/security.md). A reader
  with the default (``ros2 topic echo``, ``ros2 bag record``) requests an infinite lease and
  matches the graph's writers as before. An hour is no timeout in practice: the writers'
  participants assert liveliness every 40 min (2/3 of the lease, rmw_fastrtps), and nothing
  in the graph reacts to it.
* ``/hydro/fault_flag``, ``/hydro/plant_failsafe`` and ``/hydro/run_status``: RELIABLE,
  TRANSIENT_LOCAL, KEEP_LAST 1 on both sides - a latched state: a late subscriber (a monitor,
  ``ros2 topic echo``) gets the current I_m / fail-safe state / run state at once and nothing
  else. They are published on change (the flag once at the first sample, then at every
  transition), so a depth-1 writer has nothing to overwrite; the per-sample ``i_m`` of
  ``/hydro/detector_status`` (deep history) is the complete record of every transition.
* ``/clock``: KEEP_LAST 1, BEST_EFFORT, VOLATILE - what ``rclpy.time_source.TimeSource``
  subscribes with and what rclcpp's ``ClockQoS`` / ``ros2 bag play --clock`` use. Only the latest
  time matters.
* ``/diagnostics``: RELIABLE, VOLATILE, KEEP_LAST 10 (the rclpy/rclcpp default, as
  diagnostic_updater uses).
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
DRIVER_SUB = _profile(SAMPLE_SUB_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
"""The adapter's subscriptions of a driver's topics: best effort matches a reliable or a
sensor-data writer; no graph lease (a driver's default QoS offers none)."""
