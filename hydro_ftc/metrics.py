"""Metrics of a run, computed from its trace (no ROS import).

A *trace* is a dict of equal-length numpy arrays, one entry per control sample k, with the
field names of :mod:`hydro_ftc.topics` (``t_s``, ``y_m``, ``u_v``, ``theta_hat``, ``v3``,
``vr``, ``i_m``, ``q_leak_lpm``, ...). The offline simulator builds it directly, ``hydro-ftc
analyze`` rebuilds it from a bag; both call :func:`compute_metrics`, so their numbers agree.
"""
from __future__ import annotations

import numpy as np

TRACE_FIELDS = ('sample', 't_s', 'y_m', 'v_mps', 'a_mps2', 'p1_pa', 'p2_pa', 'xv_a',
                'y_ref_m', 'u_v', 'u_unsat_v', 'z1_m', 'z2_mps', 'z3_n', 'theta_hat',
                'leak_lpm_est', 'ftc_active', 'v3', 'vr', 'i_m', 'residual', 'raw_violation',
                'q_leak_lpm', 'fault_leak_lpm', 'ct_true', 'eta')


def _window_stats(t, z1, lo, hi):
    mask = (t >= lo) & (t < hi)
    if not mask.any():
        return None, None
    seg = z1[mask]
    return float(np.sqrt(np.mean(seg * seg))), float(np.max(np.abs(seg)))


def _max_ratio(v3, vr):
    v3, vr = np.asarray(v3, dtype=float), np.asarray(vr, dtype=float)
    ok = vr > 0.0
    return float(np.max(v3[ok] / vr[ok])) if ok.any() else None


def compute_metrics(trace, scenario_info):
    """Metrics dict of a run.

    ``scenario_info`` holds ``t_f_s`` (fault time), ``ct`` (true C_t), ``period_s``.
    ``alarm_time_before_fault_s`` is the total time with I_m = 1 before T_f (for a run with
    no fault, C_t = 0, over the whole run: then every alarm is false).
    """
    t = np.asarray(trace['t_s'], dtype=float)
    i_m = np.asarray(trace['i_m'], dtype=float) > 0.5
    z1 = np.asarray(trace['z1_m'], dtype=float)
    dt = float(scenario_info['period_s'])
    t_f = float(scenario_info['t_f_s'])
    ct = float(scenario_info['ct'])
    t_end = round(len(t) * dt, 9)
    first = float(t[np.argmax(i_m)]) if i_m.any() else None
    horizon = t < t_f if ct > 0.0 else np.ones_like(i_m)
    rms_a, max_a = _window_stats(t, z1, 1.0, t_f)
    rms_b, max_b = _window_stats(t, z1, t_end - 5.0, t_end)
    metrics = {
        'first_detection_s': first,
        'detection_delay_s': (first - t_f) if (first is not None and ct > 0.0) else None,
        'alarm_time_before_fault_s': float(np.count_nonzero(i_m & horizon)) * dt,
        'alarm_time_total_s': float(np.count_nonzero(i_m)) * dt,
        'raw_violation_time_s': float(np.count_nonzero(
            np.asarray(trace['raw_violation'], dtype=float) > 0.5)) * dt,
        'max_v3_over_vr': _max_ratio(trace['v3'], trace['vr']),
        'theta_hat_final': float(trace['theta_hat'][-1]),
        'ct_true': ct,
        'theta_hat_rel_error': (abs(float(trace['theta_hat'][-1]) - ct) / ct) if ct > 0 else None,
        'max_leak_flow_lpm': float(np.max(np.abs(trace['q_leak_lpm']))),
        'max_fault_leak_flow_lpm': float(np.max(np.abs(trace['fault_leak_lpm']))),
        'max_abs_u_v': float(np.max(np.abs(trace['u_v']))),
        'rms_z1_m_1_to_tf': rms_a,
        'max_abs_z1_m_1_to_tf': max_a,
        'rms_z1_m_last5': rms_b,
        'max_abs_z1_m_last5': max_b,
        'sim_seconds': t_end,
        'samples': int(len(t)),
    }
    return metrics
