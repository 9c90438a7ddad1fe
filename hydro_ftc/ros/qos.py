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
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

SAMPLE_SUB_DEPTH = 100
SAMPLE_PUB_DEPTH = 5000


def _profile(depth: int, reliability: ReliabilityPolicy = ReliabilityPolicy.RELIABLE,
             durability: DurabilityPolicy = DurabilityPolicy.VOLATILE) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


SAMPLE_PUB = _profile(SAMPLE_PUB_DEPTH)
"""Publishers of per-sample topics."""
SAMPLE_SUB = _profile(SAMPLE_SUB_DEPTH)
"""Node subscriptions of per-sample topics."""
OBSERVER_SUB = _profile(SAMPLE_PUB_DEPTH)
"""Subscriptions of observers that must not lose anything (tests, benchmark, recorder-like)."""
LATCHED = _profile(1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Latched state topics (run status, fault flag, plant fail-safe), publishers and subscribers."""
CLOCK = _profile(1, reliability=ReliabilityPolicy.BEST_EFFORT)
"""``/clock`` (publisher; the rclpy TimeSource subscribes with the same)."""
DIAGNOSTICS = _profile(10)
"""``/diagnostics``."""
