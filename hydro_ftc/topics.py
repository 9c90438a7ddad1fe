"""Topic names and the field layout of every per-sample message (no ROS import).

Per-sample data travel as ``std_msgs/Float64MultiArray`` with a self-describing layout, one of
two (``hydro_ftc.ros.messages`` packs and unpacks both):

* 1-row, one message per sample (:data:`STATE`, :data:`COMMAND`, :data:`DETECTOR_STATUS`):
  ``layout.dim[0].label`` is the comma-separated list of field names below, ``size`` the
  number of fields F, ``stride`` the same; ``data_offset`` is 0.
* batched (:data:`BATCHED_TOPICS`: :data:`PLANT_TRUTH`, :data:`CONTROLLER_STATUS`), one
  message per ``batch`` samples (graph parameter, default :data:`DEFAULT_BATCH`; the last
  message of a run holds the remaining rows): ``dim[0]`` = label ``sample``, size = rows in
  this message, stride = rows*F; ``dim[1]`` = label the comma-separated field names, size =
  stride = F; ``data`` row-major. These two topics are off the lockstep critical path and no
  node consumes them per sample; batching saves ~90 % of their DDS deliveries.

In every row fields 0 and 1 are the sample index ``sample`` (k, counting from 0) and the sample
time ``t_s`` (simulated seconds), so a bag can be checked for gaps and order either way.
"""

STATE = '/hydro/state'
"""Measured plant state at sample k (plant -> controller, detector)."""
STATE_FIELDS = ('sample', 't_s', 'y_m', 'v_mps', 'a_mps2', 'p1_pa', 'p2_pa', 'xv_a')

PLANT_TRUTH = '/hydro/plant_truth'
"""Ground truth of the fault at sample k (plant -> recorder/analysis only; no node uses it).

Batched (see :data:`BATCHED_TOPICS`)."""
PLANT_TRUTH_FIELDS = ('sample', 't_s', 'q_leak_m3ps', 'q_leak_lpm', 'ct_true', 'eta',
                      'u_applied_v')

COMMAND = '/hydro/command'
"""Valve command u_k computed from the state of sample k (controller -> plant)."""
COMMAND_FIELDS = ('sample', 't_s', 'u_v')

CONTROLLER_STATUS = '/hydro/controller_status'
"""Controller internals at sample k: estimate of C_t and its leak flow, errors z1..z3.

Batched (see :data:`BATCHED_TOPICS`)."""
CONTROLLER_STATUS_FIELDS = ('sample', 't_s', 'theta_hat', 'leak_lpm_est', 'z1_m', 'z2_mps',
                            'z3_n', 'u_unsat_v', 'ftc_active')

DETECTOR_STATUS = '/hydro/detector_status'
"""Detector at sample k: V3 (39), Vr (42), flag I_m (45), residual r (46)."""
DETECTOR_STATUS_FIELDS = ('sample', 't_s', 'v3', 'vr', 'i_m', 'residual', 'raw_violation')

FAULT_FLAG = '/hydro/fault_flag'
"""I_m (45) as std_msgs/Bool, every sample, transient-local (late subscribers see the state)."""

RESIDUAL = '/hydro/residual'
"""r(t) (46) as std_msgs/Float64, every sample."""

BATCHED_TOPICS = (PLANT_TRUTH, CONTROLLER_STATUS)
"""Topics published in batches of ``batch`` rows (the batched layout above)."""
DEFAULT_BATCH = 10
"""Default rows per message of :data:`BATCHED_TOPICS` (graph parameter ``batch``)."""

CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'


def field_index(fields, name):
    """Index of ``name`` in a field tuple (raises KeyError with the allowed names)."""
    try:
        return fields.index(name)
    except ValueError:
        raise KeyError(f'{name!r} is not a field; fields are {", ".join(fields)}') from None
