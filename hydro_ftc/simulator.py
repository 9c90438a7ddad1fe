"""Offline closed-loop simulation: plant + controller + detector at the control rate.

Step semantics (the node graph's lockstep protocol is the same, sample for sample):

* sample k at t_k = k T: the plant's measured state x_k;
* the detector turns x_k into V3_k, Vr_k, I_m(k);
* the controller turns x_k and I_m(k-1) (the flag of the previous sample; 0 for k = 0) into
  u_k and advances theta_hat;
* the plant holds u_k over [t_k, t_k+1) (zero-order hold) and integrates to x_k+1.

No ROS import. :class:`ClosedLoop` is the per-sample engine that the nodes reuse piecewise;
:func:`simulate` runs a whole scenario and returns the trace and metrics.
"""
from __future__ import annotations

import time

import numpy as np

from .controller import Controller, DesignModel
from .detector import Detector
from .metrics import TRACE_FIELDS, compute_metrics
from .plant import M3PS_TO_LPM, Plant, fault_profile, signed_sqrt
from .trajectory import make_trajectory


def cached_trajectory(traj):
    """``traj`` with a one-entry cache: controller, detector and recording ask for the same t."""
    last = [None, None]

    def cached(t_s):
        if last[0] != t_s:
            last[0], last[1] = t_s, traj(t_s)
        return last[1]

    return cached


def build_components(scenario):
    """(plant, controller, detector, trajectory) for a :class:`~hydro_ftc.params.Scenario`."""
    T = scenario.sim.control_period_s
    traj = cached_trajectory(make_trajectory(scenario.trajectory))
    dm = DesignModel.from_params(scenario.plant, scenario.design)
    plant = Plant(scenario.plant, scenario.fault)
    controller = Controller(dm, traj, T)
    detector = Detector(dm, scenario.design, scenario.detector, traj, T)
    return plant, controller, detector, traj


def plant_truth(plant):
    """(q_leak_lpm, fault_leak_lpm, ct_true, eta) of the plant at its current time."""
    p, fault = plant.params, plant.fault
    y, v, p1, p2, _, _ = plant.x
    eta = fault_profile(plant.t_s, fault)
    fault_flow = eta * fault.ct * signed_sqrt(p1 - p2, p.orifice_reg_pa)
    return plant.leak_flow_m3ps() * M3PS_TO_LPM, fault_flow * M3PS_TO_LPM, fault.ct, eta


def scenario_info(scenario):
    """What :func:`~hydro_ftc.metrics.compute_metrics` needs to know about the scenario."""
    return {'t_f_s': scenario.fault.t_f_s, 'ct': scenario.fault.ct,
            'period_s': scenario.sim.control_period_s}


def simulate(scenario, progress=None):
    """Run ``scenario``; return ``(trace, metrics)`` (trace: dict of numpy arrays)."""
    plant, controller, detector, traj = build_components(scenario)
    T = scenario.sim.control_period_s
    n = scenario.n_samples
    rows = np.empty((n, len(TRACE_FIELDS)))
    flag_prev = False
    wall0 = time.perf_counter()
    for k in range(n):
        t = k * T
        plant.t_s = t  # exact sample time (no drift from repeated addition)
        y, v, a, p1, p2, xv = plant.measurement()
        det = detector.update(t, y, v, p1, p2)
        ctl = controller.compute(t, y, v, a, p1, p2, flag_prev)
        q_lpm, qf_lpm, ct, eta = plant_truth(plant)
        rows[k] = (k, t, y, v, a, p1, p2, xv, traj(t)[0], ctl.u_v, ctl.u_unsat_v, ctl.z1_m,
                   ctl.z2_mps, ctl.z3_n, ctl.theta_hat, ctl.leak_lpm_est, ctl.ftc_active,
                   det.v3, det.vr, det.i_m, det.residual, det.raw_violation, q_lpm, qf_lpm,
                   ct, eta)
        plant.step(ctl.u_v, T)
        flag_prev = det.i_m
        if progress is not None and k % 1000 == 0:
            progress(t, det.i_m)
    wall = time.perf_counter() - wall0
    trace = {name: rows[:, i] for i, name in enumerate(TRACE_FIELDS)}
    metrics = compute_metrics(trace, scenario_info(scenario))
    metrics['wall_seconds'] = wall
    metrics['scenario'] = scenario.name
    metrics['controller'] = scenario.design.controller
    return trace, metrics
