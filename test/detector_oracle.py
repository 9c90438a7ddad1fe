"""Independent numpy oracles of the detector's equations and of the run metrics (issue 33),
for test/test_detector_oracles.py, test/test_analysis_replay.py and test/test_analysis_bag.py.

Written from the equations as the project states them (hydro_ftc/core/detector.py,
hydro_ftc/core/controller.py, docs/architecture.md), without the project's DesignModel,
backstepping_errors, lyapunov_v3, threshold_vr or detector_update:

* z1 = y - x1d, z2 = v - (x1d' - k1 z1) (24),
  alpha2 = B v + A_f atan(c v) + m (x1d'' - k1 (v - x1d')) - k2 z2 (26), k2 = k2s1 + delta_d^2 /
  (4 eps2) (29), z3 = A1 P1 - A2 P2 - alpha2;
* V3 = m z2^2 / 2 + z3^2 / 2 (39);
* Vr(t) = exp(-lambda t) V3(0) + eps / lambda (1 - exp(-lambda t)), lambda = 2 min(k2s1 / m,
  k3s1), eps = eps2 + eps3 (42);
* I_m (45) with persistence p: rises at the ceil(p/T)-th consecutive sample with V3 > Vr
  (the first one for p = 0); with ``latch`` it stays, without it it falls at the first sample
  with V3 <= Vr.

For a scenario without model mismatch, an atan S_f and the paper's trajectory, over a trace
without samples outside the envelope (one bound from the first sample).
"""
import math

import numpy as np

from hydro_ftc.core.trajectory import paper_trajectory


def oracle_v3(scen, trace):
    """(z1, z2, z3, V3) of (24), (26), (39) from the trace's measured state."""
    p, d = scen.plant, scen.design
    assert d.sf_shape == 'atan' and scen.trajectory.kind == 'paper'
    ref = np.array([paper_trajectory(t, scen.trajectory.sine_amplitude,
                                     scen.trajectory.frequency_hz) for t in trace['t_s']])
    xd, xd1, xd2 = ref[:, 0], ref[:, 1], ref[:, 2]
    y, v, p1, p2 = trace['y_m'], trace['v_mps'], trace['p1_pa'], trace['p2_pa']
    k2 = d.k2s1 + d.delta_d_n ** 2 / (4.0 * d.eps2)
    z1 = y - xd
    z2 = v - (xd1 - d.k1 * z1)
    alpha2 = (p.b_nspm * v + d.a_f_n * np.arctan(d.sf_slope_spm * v)
              + p.m_kg * (xd2 - d.k1 * (v - xd1)) - k2 * z2)
    z3 = p.a1_m2 * p1 - p.a2_m2 * p2 - alpha2
    return z1, z2, z3, 0.5 * p.m_kg * z2 ** 2 + 0.5 * z3 ** 2


def oracle_vr(scen, t, v3_0):
    d = scen.design
    lam = 2.0 * min(d.k2s1 / scen.plant.m_kg, d.k3s1)
    eps = d.eps2 + d.eps3
    e = np.exp(-lam * t)
    return e * v3_0 + eps / lam * (1.0 - e)


def oracle_flag(raw, persistence_s, period_s, latch):
    """I_m of the persistence/latch rule on the raw violations V3 > Vr (loop, not vectorised
    like the oracle above: the rule is sequential)."""
    need = max(1, math.ceil(persistence_s / period_s - 1e-9))
    out, run, flag = np.zeros(len(raw), bool), 0, False
    for k, r in enumerate(raw):
        run = run + 1 if r else 0
        flag = (flag or run >= need) if latch else run >= need
        out[k] = flag
    return out


def oracle_detections(scen, trace):
    """(raw V3 > Vr, I_m) of the oracle over the trace's measured states."""
    assert scen.mismatch.m == scen.mismatch.b == 0.0    # the design model is the plant's
    _, _, _, v3 = oracle_v3(scen, trace)
    vr = oracle_vr(scen, trace['t_s'] - trace['t_s'][0], v3[0])
    raw = v3 > vr
    period = scen.sim.control_period_s
    return raw, oracle_flag(raw, scen.detector.persistence_s, period, scen.detector.latch)


def oracle_first_detection(scen, trace):
    """t of the first sample with I_m = 1 by the oracle (None: never)."""
    _, flag = oracle_detections(scen, trace)
    return float(trace['t_s'][np.argmax(flag)]) if flag.any() else None


def trace_metrics_oracle(trace, t_f_s, period_s):
    """Run metrics of a trace with one fault from ``t_f_s`` on, by numpy masks (not the
    project's MetricsAccumulator): I_m and raw-violation times, the first detection and its
    delay, the peaks of |u|, |q_leak|, |fault leak|, z1 over [1 s, T_f) and over the last 5 s,
    the final theta_hat, the sample count."""
    t, im = trace['t_s'], trace['i_m'] > 0.5
    n = len(t)
    t_end = n * period_s
    first = float(t[np.argmax(im)]) if im.any() else None
    after = im & (t >= t_f_s)
    a = trace['z1_m'][(t >= 1.0) & (t < t_f_s)]
    b = trace['z1_m'][(t >= t_end - 5.0) & (t < t_end)]
    theta = trace['theta_hat'][np.isfinite(trace['theta_hat'])]
    return {
        'first_detection_s': first,
        'detection_delay_s': float(t[np.argmax(after)]) - t_f_s if after.any() else None,
        'alarm_time_total_s': np.count_nonzero(im) * period_s,
        'alarm_time_before_fault_s': np.count_nonzero(im & (t < t_f_s)) * period_s,
        'raw_violation_time_s': np.count_nonzero(trace['raw_violation'] > 0.5) * period_s,
        'max_abs_u_v': float(np.max(np.abs(trace['u_v']))),
        'max_leak_flow_lpm': float(np.max(np.abs(trace['q_leak_lpm']))),
        'max_fault_leak_flow_lpm': float(np.max(np.abs(trace['fault_leak_lpm']))),
        'rms_z1_m_1_to_tf': float(np.sqrt(np.mean(a ** 2))),
        'max_abs_z1_m_1_to_tf': float(np.max(np.abs(a))),
        'rms_z1_m_last5': float(np.sqrt(np.mean(b ** 2))),
        'max_abs_z1_m_last5': float(np.max(np.abs(b))),
        'theta_hat_final': float(theta[-1]),
        'samples': n,
    }
