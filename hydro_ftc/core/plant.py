"""Single-rod electro-hydraulic actuator: the simulated plant, eqs (1)-(12) (no ROS import).

State ``x = (y_m, v_mps, p1_pa, p2_pa, xv_a, xvdot_aps)``: load position and velocity, chamber
pressures, and the spool position expressed, like eq (6), as the equivalent valve current
(x_v = k_i u in steady state, so Q = k_q x_v sqrt(dP)). For the static valve x_v follows u
instantly; for the first-order valve (9) ``xvdot`` is unused.

Modelling choices (docs/convergence.md has the evidence):

* Friction (2)-(3) in the standard Stribeck form F_s = [f_c + (f_s - f_c) exp(-(|v|/v_s)^sigma)]
  sgn(v) (the transcribed exp(-1/|v|^sigma) is a typo, docs/notes.md §3).
* Orifice terms sqrt(|dP|) (6), (11) have infinite slope at dP = 0 (and as P -> P_s). They are
  regularised as dP/sqrt(reg) for |dP| < reg (``plant.orifice_reg_pa``, default 1e4 Pa, 0.14 %
  of P_s): continuous, finite slope, exact outside the band.
* Fixed-step classical RK4 with ``plant.substeps`` substeps per control period; after each
  substep the pressures are clamped to [P_r, P_s] and the piston to the stroke (inelastic end
  stops), so the state never leaves the admissible box.
* The input u is saturated to +-u_max (the controller also saturates; the plant is the
  authority).

Fault classes (issue 17; all share the onset profile eta(t - T_f) of (12), ``fault.t_f_s`` and
``fault.mu``; each is off at its default):

* ``fault.ct`` - internal leakage across the piston, (11).
* ``fault.ext_leak_a_ct`` / ``fault.ext_leak_b_ct`` - external leak from chamber 1 / 2 to the
  tank, a turbulent orifice q = eta C sqrt(max(P_i - P_r, 0)) removed from that chamber only
  (:func:`external_leak_flows_m3ps`).
* ``fault.supply_drop_pa`` - the supply pressure seen by the valve is P_s - eta x this
  (:func:`supply_pressure_pa`; the pressure clamp stays at the nominal P_s).
* ``fault.p1_bias_pa`` / ``fault.p2_bias_pa`` - a bias eta x b of the P1 / P2 *measurement*;
  the plant itself is healthy (:func:`pressure_bias_pa`, applied by the measurement).
* ``fault.friction_scale`` - F_c, F_s and B multiplied by 1 + eta (scale - 1)
  (:func:`friction_factor`).
* ``fault.valve_gain_scale`` - k_q multiplied by 1 + eta (scale - 1) (:func:`valve_gain_factor`).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Tuple

if TYPE_CHECKING:
    from .params import FaultParams, PlantParams

State = Tuple[float, float, float, float, float, float]
"""(y_m, v_mps, p1_pa, p2_pa, xv_a, xvdot_aps)."""

M3PS_TO_LPM = 60_000.0
"""m^3/s -> L/min."""

# The choices of ``plant.valve_model`` and ``plant.friction_model`` the functions below test
# for. The compiled core (hydro_ftc/core/batch.py) binds these names to the choice's index and
# passes the field as that index: no string crosses its hot loop.
VALVE_STATIC = 'static'
VALVE_FIRST_ORDER = 'first_order'
VALVE_SECOND_ORDER = 'second_order'
FRICTION_KARNOPP = 'karnopp'


def signed_sqrt(x: float, reg: float) -> float:
    """sqrt(|x|) sgn(x), replaced by x/sqrt(reg) for |x| < reg (finite slope at 0)."""
    if x >= reg:
        return math.sqrt(x)
    if x <= -reg:
        return -math.sqrt(-x)
    return x / math.sqrt(reg)


EXP_ZERO_BELOW = -746.0
"""exp(x) is exactly 0.0 in IEEE double for every x below this (exp(-745.14) is already below
half the smallest subnormal, 4.94e-324, and rounds to 0)."""


def stribeck_factor(v_mps: float, p: PlantParams) -> float:
    """The Stribeck decay exp(-(|v| / v_s)^sigma) of (3).

    Exactly 0.0 beyond |v| = 27.3 v_s when sigma >= 2 (then (|v|/v_s)^sigma >= (|v|/v_s)^2 >
    746.5 and exp of minus that rounds to 0): the pow and exp calls are skipped there - the
    same value. With v_s = 0.013 m/s that is |v| > 0.36 m/s, ~40 % of the plant's derivative
    calls in the paper's 1 Hz trajectory, where libm's underflow path (errno, the SVID
    wrapper) made the exp cost ~3x its usual ~10 ns (measured, docs/campaigns.md)."""
    r = abs(v_mps) / p.stribeck_velocity_mps
    if r * r > 746.5 and p.stribeck_sigma >= 2.0:
        return 0.0
    x = -(r ** p.stribeck_sigma)
    return 0.0 if x < EXP_ZERO_BELOW else math.exp(x)


def stribeck_friction_n(v_mps: float, p: PlantParams) -> float:
    """Friction F_f = B v + F_s(v), eqs (2)-(3), standard Stribeck form (N).

    sgn(v) is regularised as tanh(v / v_reg) (``plant.friction_reg_mps``): with a true sign
    function an explicit integrator chatters at standstill (the force flips by 2 f_s every
    step); the regularised model behaves as viscous stiction below v_reg.
    """
    fs = p.fc_n + (p.fs_n - p.fc_n) * stribeck_factor(v_mps, p)
    return p.b_nspm * v_mps + fs * math.tanh(v_mps / p.friction_reg_mps)


def friction_n(v_mps: float, net_force_n: float, p: PlantParams, scale: float) -> float:
    """Friction force of the plant's friction model (``plant.friction_model``), N.

    ``scale`` multiplies F_c, F_s and B (1 when healthy; :func:`friction_factor`).

    ``stribeck``: :func:`stribeck_friction_n`. ``karnopp``: inside the stick band
    |v| < ``karnopp_velocity_mps`` the static friction balances the net driving force
    ``net_force_n`` (pressure force minus external force) up to f_s, so a stuck load stays
    stuck; outside it (2)-(3) with the exact sign of v (no regularisation).
    """
    if p.friction_model == FRICTION_KARNOPP:
        if abs(v_mps) < p.karnopp_velocity_mps:
            return max(-scale * p.fs_n, min(scale * p.fs_n, net_force_n))
        fs = p.fc_n + (p.fs_n - p.fc_n) * stribeck_factor(v_mps, p)
        return scale * (p.b_nspm * v_mps + (fs if v_mps > 0.0 else -fs))
    return scale * stribeck_friction_n(v_mps, p)


def fault_profile(t_s: float, fault: FaultParams) -> float:
    """Time profile eta(t - T_f) of eq (12): 0 before T_f, 1 - exp(-mu (t - T_f)) after."""
    if t_s < fault.t_f_s:
        return 0.0
    return 1.0 - math.exp(-fault.mu * (t_s - fault.t_f_s))


def fault_active(fault: FaultParams) -> bool:
    """True if any fault class is set (C_t, an external leak, a supply drop, a pressure-sensor
    bias, a friction or valve-gain scale other than 1); its onset is ``fault.t_f_s``."""
    return (fault.ct > 0.0 or fault.ext_leak_a_ct > 0.0 or fault.ext_leak_b_ct > 0.0
            or fault.supply_drop_pa > 0.0 or fault.p1_bias_pa != 0.0 or fault.p2_bias_pa != 0.0
            or fault.friction_scale != 1.0 or fault.valve_gain_scale != 1.0)


def fault_eta(t_s: float, fault: FaultParams) -> float:
    """eta(t - T_f) of (12) if any fault class is set, else 0."""
    if fault_active(fault):
        return fault_profile(t_s, fault)
    return 0.0


def friction_factor(t_s: float, fault: FaultParams) -> float:
    """Multiplier 1 + eta (friction_scale - 1) of F_c, F_s and B (fault class friction)."""
    if fault.friction_scale != 1.0:
        return 1.0 + fault_profile(t_s, fault) * (fault.friction_scale - 1.0)
    return 1.0


def valve_gain_factor(t_s: float, fault: FaultParams) -> float:
    """Multiplier 1 + eta (valve_gain_scale - 1) of k_q (fault class valve_gain)."""
    if fault.valve_gain_scale != 1.0:
        return 1.0 + fault_profile(t_s, fault) * (fault.valve_gain_scale - 1.0)
    return 1.0


def supply_pressure_pa(t_s: float, p: PlantParams, fault: FaultParams) -> float:
    """Supply pressure at the valve, P_s - eta supply_drop_pa (fault class supply_drop), Pa."""
    if fault.supply_drop_pa > 0.0:
        return p.ps_pa - fault_profile(t_s, fault) * fault.supply_drop_pa
    return p.ps_pa


def pressure_bias_pa(t_s: float, fault: FaultParams) -> Tuple[float, float]:
    """Bias (eta b1, eta b2) of the P1 / P2 measurement (fault classes p1_bias, p2_bias), Pa."""
    if fault.p1_bias_pa != 0.0 or fault.p2_bias_pa != 0.0:
        eta = fault_profile(t_s, fault)
        return eta * fault.p1_bias_pa, eta * fault.p2_bias_pa
    return 0.0, 0.0


def external_leak_flows_m3ps(p1_pa: float, p2_pa: float, t_s: float, p: PlantParams,
                             fault: FaultParams) -> Tuple[float, float]:
    """External leak flows (q_a, q_b) from chamber 1 / chamber 2 to the tank (m^3/s):
    q_i = eta C_i sqrt(max(P_i - P_r, 0)) (the orifice regularisation of (11) near 0)."""
    qa = 0.0
    qb = 0.0
    if fault.ext_leak_a_ct > 0.0 or fault.ext_leak_b_ct > 0.0:
        eta = fault_profile(t_s, fault)
        reg = p.orifice_reg_pa
        if fault.ext_leak_a_ct > 0.0:
            qa = eta * fault.ext_leak_a_ct * signed_sqrt(max(p1_pa - p.pr_pa, 0.0), reg)
        if fault.ext_leak_b_ct > 0.0:
            qb = eta * fault.ext_leak_b_ct * signed_sqrt(max(p2_pa - p.pr_pa, 0.0), reg)
    return qa, qb


def fault_leak_flow_m3ps(p1_pa: float, p2_pa: float, t_s: float, p: PlantParams,
                         fault: FaultParams) -> float:
    """The fault part of (11): eta(t - T_f) C_t sqrt|P_L| sgn P_L (m^3/s)."""
    if fault.ct > 0.0:
        return fault_profile(t_s, fault) * fault.ct * signed_sqrt(p1_pa - p2_pa,
                                                                  p.orifice_reg_pa)
    return 0.0


def leakage_flow_m3ps(p1_pa: float, p2_pa: float, t_s: float, p: PlantParams,
                      fault: FaultParams) -> float:
    """Internal leakage q_leak = C_l P_L + eta C_t sqrt|P_L| sgn P_L, eq (11) (m^3/s)."""
    q = p.cl_m3ps_pa * (p1_pa - p2_pa)
    if fault.ct > 0.0:
        q += fault_leak_flow_m3ps(p1_pa, p2_pa, t_s, p, fault)
    return q


def valve_flows_m3ps(xv_a: float, p1_pa: float, p2_pa: float, p: PlantParams,
                     ps_pa: float, kq: float) -> Tuple[float, float]:
    """Servovalve flows (Q1, Q2) of eqs (6)-(8) (m^3/s); x_v in A (current equivalent).

    ``ps_pa`` and ``kq`` are the supply pressure and flow gain in force (``p.ps_pa``, ``p.kq``
    when healthy; :func:`supply_pressure_pa`, :func:`valve_gain_factor` under a fault)."""
    reg = p.orifice_reg_pa
    if xv_a >= 0.0:
        r1 = signed_sqrt(ps_pa - p1_pa, reg)
        r2 = signed_sqrt(p2_pa - p.pr_pa, reg)
    else:
        r1 = signed_sqrt(p1_pa - p.pr_pa, reg)
        r2 = signed_sqrt(ps_pa - p2_pa, reg)
    return kq * xv_a * r1, kq * xv_a * r2


def external_force_n(t_s: float, p: PlantParams) -> float:
    """External force F_e(t) = fe + fe_amp sin(2 pi fe_freq t) + fe_step [t >= t_step] (N)."""
    fe = p.fe_n
    if p.fe_amp_n != 0.0:
        fe += p.fe_amp_n * math.sin(2.0 * math.pi * p.fe_freq_hz * t_s)
    if p.fe_step_n != 0.0 and t_s >= p.fe_step_t_s:
        fe += p.fe_step_n
    return fe


def derivative(t_s: float, x: State, u_v: float, p: PlantParams, fault: FaultParams) -> State:
    """Right-hand side dx/dt of eqs (1), (4), (9)/(10) for the state tuple ``x``, with the
    plant fault classes of the module docstring (external leaks in (4), the supply drop and
    valve gain in (6), the friction scale in (2)-(3)).

    ``u_v`` must already be saturated. This is the reference implementation; :func:`rk4_step`
    integrates it.
    """
    y, v, p1, p2, xv, xvd = x
    if p.valve_model == VALVE_STATIC:
        xv = p.ki_apv * u_v
    q1, q2 = valve_flows_m3ps(xv, p1, p2, p, supply_pressure_pa(t_s, p, fault),
                              p.kq * valve_gain_factor(t_s, fault))
    q_leak = leakage_flow_m3ps(p1, p2, t_s, p, fault)
    qa, qb = external_leak_flows_m3ps(p1, p2, t_s, p, fault)
    v1 = p.v01_m3 + p.a1_m2 * y
    v2 = p.v02_m3 - p.a2_m2 * y
    dp1 = p.beta_e_pa / v1 * (-p.a1_m2 * v - q_leak + q1 - qa)
    dp2 = p.beta_e_pa / v2 * (p.a2_m2 * v + q_leak - q2 - qb)
    net = p1 * p.a1_m2 - p2 * p.a2_m2 - external_force_n(t_s, p)
    acc = (net - friction_n(v, net, p, friction_factor(t_s, fault))) / p.m_kg
    if p.valve_model == VALVE_SECOND_ORDER:
        w = p.omega_v_radps
        dxv, dxvd = xvd, -w * w * xv - 2.0 * p.zeta_v * w * xvd + p.ki_apv * w * w * u_v
    elif p.valve_model == VALVE_FIRST_ORDER:
        dxv, dxvd = (-xv + p.ki_apv * u_v) / p.tau_v_s, 0.0
    else:
        dxv, dxvd = 0.0, 0.0
    return (v, acc, dp1, dp2, dxv, dxvd)


def rk4_step(t0_s: float, x: State, u: float, dt_s: float, p: PlantParams,
             fault: FaultParams) -> State:
    """The state after holding the (saturated) input ``u`` over [t0, t0 + dt]: classical RK4
    with ``p.substeps`` substeps; after each substep the pressures are clamped to [P_r, P_s]
    and the piston to the stroke (inelastic end stops)."""
    n = p.substeps
    h = dt_s / n
    t = t0_s
    pr, ps, ymin, ymax = p.pr_pa, p.ps_pa, p.y_min_m, p.y_max_m
    f = derivative
    for i in range(n):
        y, v, p1, p2, xv, xvd = x
        a1, b1, c1, d1, e1, g1 = f(t, x, u, p, fault)
        th = t + 0.5 * h
        hh = 0.5 * h
        a2, b2, c2, d2, e2, g2 = f(th, (y + hh * a1, v + hh * b1, p1 + hh * c1, p2 + hh * d1,
                                        xv + hh * e1, xvd + hh * g1), u, p, fault)
        a3, b3, c3, d3, e3, g3 = f(th, (y + hh * a2, v + hh * b2, p1 + hh * c2, p2 + hh * d2,
                                        xv + hh * e2, xvd + hh * g2), u, p, fault)
        t = t0_s + (i + 1) * h
        a4, b4, c4, d4, e4, g4 = f(t, (y + h * a3, v + h * b3, p1 + h * c3, p2 + h * d3,
                                       xv + h * e3, xvd + h * g3), u, p, fault)
        h6 = h / 6.0
        y += h6 * (a1 + 2.0 * (a2 + a3) + a4)
        v += h6 * (b1 + 2.0 * (b2 + b3) + b4)
        p1 += h6 * (c1 + 2.0 * (c2 + c3) + c4)
        p2 += h6 * (d1 + 2.0 * (d2 + d3) + d4)
        xv += h6 * (e1 + 2.0 * (e2 + e3) + e4)
        xvd += h6 * (g1 + 2.0 * (g2 + g3) + g4)
        p1 = pr if p1 < pr else (ps if p1 > ps else p1)
        p2 = pr if p2 < pr else (ps if p2 > ps else p2)
        if y < ymin:
            y, v = ymin, max(v, 0.0)
        elif y > ymax:
            y, v = ymax, min(v, 0.0)
        x = (y, v, p1, p2, xv, xvd)
    if p.valve_model == VALVE_STATIC:
        x = (x[0], x[1], x[2], x[3], p.ki_apv * u, 0.0)
    return x


def saturate(u_v: float, u_max_v: float) -> float:
    """Input saturation |u| <= u_max."""
    return u_max_v if u_v > u_max_v else (-u_max_v if u_v < -u_max_v else u_v)
