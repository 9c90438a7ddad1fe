"""Fault isolation: which fault is it, with evidence (issue 17; no ROS import).

The paper's detector (45) says *that* the closed loop misbehaves (V3 > Vr); it cannot say why,
and its FTC (47) then reads any cause as an internal leak. This stage decides among
:data:`CLASSES` from residuals of the design model (13)-(18) that an engineer can recompute by
hand from the measured state, and carries the numbers behind every decision.

Method (the structured-residual / parity-relation approach of Gertler [1] and Isermann [2], with
the single-fault generalised-likelihood-ratio test of Willsky & Jones [3], Basseville &
Nikiforov [4]):

1. **Analytical redundancy relations** - the three balance equations of the actuator, evaluated
   on the measured y, v, P1, P2 and spool position x_v (the state record) with the *design*
   model's parameters (the nominal physics; never the plant's fault):

   * chamber 1 continuity (4): r1 = V1/beta P1' + A1 v + C_l P_L - Q1(x_v, P)
   * chamber 2 continuity (4): r2 = V2/beta P2' - A2 v - C_l P_L + Q2(x_v, P)
   * force balance (1), (13): rf = A1 P1 - A2 P2 - m v' - B v - A_f S_f(v)

   Q1, Q2 are (6) with x_v = the measured spool position (valve current equivalent, A). In a
   healthy actuator r1, r2 are 0 up to model error and rf is the unmodelled friction (Stribeck
   vs A_f S_f) and load. Derivatives come from a state-variable filter: every signal of the
   relations goes through the same first-order low-pass 1/(tau s + 1) (``filter_tau_s``), and
   P', v' are the differences of the filtered P, v - so the relations hold for the filtered
   signals and sensor noise is not differentiated raw [2, ch. 9].

2. **Fault signatures** (the columns of a structure matrix [1]): each fault class enters the
   relations linearly through a regressor (phi1, phi2) of (r1, r2) with one unknown size theta:

   ==================  ======================================  ============================
   class               (phi1, phi2)                            theta
   ==================  ======================================  ============================
   internal_leak       (-s, +s), s = sgn(P_L) sqrt|P_L|  (11)  C_t, m^3/(s sqrt Pa)
   external_leak_a     (-sqrt(P1 - P_r), 0)                    C_a
   external_leak_b     (0, -sqrt(P2 - P_r))                    C_b
   supply_drop         (-k_q x_v+ / 2 sqrt(P_s - P1),          Delta P_s, Pa (linearised)
                        +k_q x_v- / 2 sqrt(P_s - P2))
   valve_gain          (Q1, -Q2)                               k_q scale - 1
   p1_bias             (C_l - dQ1/dP1, -C_l)                   b1, Pa
   p2_bias             (-C_l, C_l + dQ2/dP2)                   b2, Pa
   ==================  ======================================  ============================

   An internal leak moves flow from one chamber to the other (r1 = -r2, following the sign of
   P_L); an external leak removes it from one chamber only; a supply drop only starves the
   *supplied* chamber (its metering edge); a valve-gain change scales both edges, supply and
   return, following the spool; a pressure bias hardly moves r1, r2 but shifts rf by A1 b1 (or
   -A2 b2), and a friction rise shows in rf in phase with the design friction B v + A_f S_f(v).
   Internal leak and valve gain both give r1 ~ -r2: their regressors differ in *shape* -
   sqrt|P_L| follows the load force (acceleration), Q follows the velocity.

3. **Estimation and test**: exponentially weighted least squares (memory ``window_s``) of each
   flow hypothesis alone (single-fault assumption), S = sum w r phi, F = sum w phi^2, R = sum w
   (r1^2 + r2^2): theta_h = S/F and the share of the residual energy it explains
   e_h = S^2 / (F R) (the GLR statistic normalised by the energy; 1 = the hypothesis explains
   everything). The force relation is fitted as rf = c0 + c1 (B v + A_f S_f(v)): c0 the force
   offset (a bias), c1 the relative friction change.

4. **Decision** (each number in the evidence): a flow class needs its RMS flow
   |theta_h| sqrt(F / sum w) >= ``min_flow_lpm``, e_h >= ``min_explained`` and
   e_h - e_second >= ``min_margin``, and a physical sign (leak coefficients and supply drop
   > 0); a bias needs |c0| >= ``min_force_offset_n`` (the sensor is the one whose predicted
   continuity signature fits better); a friction change |c1| >= ``min_friction_change``. A flow
   residual above ``min_flow_lpm`` that no class explains is ``unknown``; flow and force
   channels that name different classes give ``unknown`` (two faults, or a fault outside the
   classes). A candidate becomes the decision when it has held for ``persistence_s``.

References: [1] J. Gertler, Fault Detection and Diagnosis in Engineering Systems, Marcel Dekker
1998 (structured residuals, parity relations). [2] R. Isermann, Fault-Diagnosis Systems,
Springer 2006 (parity equations, parameter estimation with state-variable filters). [3] A. S.
Willsky, H. L. Jones, "A generalized likelihood ratio approach to the detection and estimation
of jumps in linear systems", IEEE TAC 21(1), 1976. [4] M. Basseville, I. V. Nikiforov,
Detection of Abrupt Changes, Prentice Hall 1993.

Numbers: the stage is a plain function over a float64 state array
(:func:`initial_isolation_state`, :func:`isolation_update`), compiled for campaigns by
:mod:`hydro_ftc.core.batch` like the rest of the core; :func:`evidence` turns the state into the
report an engineer reads.
"""
from __future__ import annotations

import math
from collections import namedtuple
from typing import TYPE_CHECKING, Dict, Mapping, Optional

import numpy as np

from .params import IsolationParams
from .plant import M3PS_TO_LPM

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .controller import DesignModel
    from .params import Scenario

CLASSES = ('none', 'internal_leak', 'external_leak_a', 'external_leak_b', 'supply_drop',
           'p1_bias', 'p2_bias', 'friction', 'valve_gain', 'unknown')
"""Decision classes; the code of a class is its index here."""
CLASS_CODE = {c: i for i, c in enumerate(CLASSES)}
NONE, INTERNAL_LEAK, EXTERNAL_LEAK_A, EXTERNAL_LEAK_B, SUPPLY_DROP = 0, 1, 2, 3, 4
P1_BIAS, P2_BIAS, FRICTION, VALVE_GAIN, UNKNOWN = 5, 6, 7, 8, 9

FLOW_HYPOTHESES = ('internal_leak', 'external_leak_a', 'external_leak_b', 'supply_drop',
                   'valve_gain', 'p1_bias', 'p2_bias')
"""The flow hypotheses in the order of the sums in the state (index h)."""
FLOW_UNITS = ('m^3/(s*sqrt(Pa))', 'm^3/(s*sqrt(Pa))', 'm^3/(s*sqrt(Pa))', 'Pa', '1', 'Pa', 'Pa')
FLOW_CLASS_CODE = (INTERNAL_LEAK, EXTERNAL_LEAK_A, EXTERNAL_LEAK_B, SUPPLY_DROP, VALVE_GAIN,
                   P1_BIAS, P2_BIAS)
N_FLOW = 7

# The state of isolation_update: one float64 array (updated in place), its entries named by the
# offsets below. (A NamedTuple of arrays reads better but was measured 25 % slower in the
# compiled loop, 1.85 against 1.40 us a sample: numba counts a reference for every array of the
# tuple at every call that passes it and at every rebuild of the loop state.)
CLK_STARTED, CLK_START, CLK_RESTART, CLK_OUTSIDE, CLK_OUTSIDE_SAMPLES = 0, 1, 2, 3, 4
"""The first sample seen (1.0), its time, the last restart of the sums, the last sample outside
the model (a chamber at P_r or P_s: cavitation), the number of such samples."""
FILT_P1, FILT_P2, FILT_V, FILT_G1, FILT_G2, FILT_FORCE, FILT_FRICTION = range(5, 12)
"""The state-variable filter of P1, P2, v and of the algebraic terms of r1, r2, rf and of the
friction regressor."""
N_PHI = 2 * N_FLOW
PHI = 12
"""PHI + j: the filtered regressors (phi1, phi2) of :data:`FLOW_HYPOTHESES`, interleaved."""
PHI_MID = PHI + N_PHI
"""PHI_MID + j: the same at t_k - T/2 (the trapezoid of one sample: a buffer, not carried from
one sample to the next)."""
N_PAIR = 10
"""Pairs i < j of the 5 flow classes internal_leak .. valve_gain (the two-fault test)."""
SUM_W = PHI_MID + N_PHI
SUM_R, SUM_S, SUM_F, SUM_CROSS = SUM_W + 1, SUM_W + 2, SUM_W + 2 + N_FLOW, SUM_W + 2 + 2 * N_FLOW
SUM_PHI, SUM_PHI2, SUM_RF, SUM_RF_PHI, SUM_RF2 = range(SUM_CROSS + N_PAIR, SUM_CROSS + N_PAIR + 5)
SUM_END = SUM_RF2 + 1
"""SUM_W .. SUM_END: the exponentially weighted sums of the fits, restarted together: sum w,
R = sum w (r1^2 + r2^2), S_h (at SUM_S + h) and F_h (at SUM_F + h) of the flow hypotheses, the
cross sums C_ij of the pairs (from SUM_CROSS, in the order of :func:`pair_statistics`), and the
force fit's sum w phi_f, phi_f^2, rf, rf phi_f, rf^2."""
CHANGE_FLOW_E, CHANGE_FLOW_W, CHANGE_FORCE_E, CHANGE_FORCE_W = range(SUM_END, SUM_END + 4)
"""The change-point test's short-memory sums: the continuity residual's energy and weight, the
force fit's prediction error and weight."""
DEC_CLASS, DEC_CANDIDATE_SINCE, DEC_CANDIDATE, DEC_AT, DEC_FIRST, DEC_DISAGREE_SINCE = \
    range(SUM_END + 4, SUM_END + 10)
"""The class in force, since when the present candidate has held (-1: none), the candidate,
when the class was decided, the first time anything was isolated, since when the candidates
have disagreed with the decision (-1: they agree)."""
N_STATE = DEC_DISAGREE_SINCE + 1
"""Length of the isolation state array."""


IsolationModel = namedtuple('IsolationModel', (
    'm', 'a1', 'a2', 'b', 'beta', 'v01', 'v02', 'cl', 'kq', 'ps', 'pr', 'a_f',
    'coulomb_velocity', 'reg', 'alpha', 'filter_tau_s', 'lam', 'lam_fast', 'change_window_s',
    'change_ratio', 'min_data_s', 'warmup_s', 'persistence_s', 'min_flow', 'min_explained',
    'min_rss_ratio', 'min_force_offset_n', 'min_bias_fit', 'min_excitation_n', 'min_unknown_flow',
    'min_friction_change',
    'unknown_persistence_s', 'cavitation_margin_pa', 'period_s', 'load_bound_n'))
"""Constants of :func:`isolation_update` (design model + tuning), built by :func:`make_model`."""


def make_model(dm: DesignModel, ki_apv: float, params: IsolationParams, period_s: float,
               load_bound_n: float, orifice_reg_pa: float = 1.0e4) -> IsolationModel:
    """The isolation constants from the controller's design model ``dm``
    (:class:`~hydro_ftc.core.controller.DesignModel`: m, A1, A2, B, beta, V0, C_l, g = k_q k_i,
    P_s, P_r, A_f S_f), the valve gain k_i (to read x_v in A), the tuning and the load bound
    (``design.delta_d_n``: the bounded disturbance of the robust design (20b), (28); a force
    offset within it that the flows do not confirm as a pressure bias is the actuator's
    external load, part of the healthy model)."""
    tau = params.filter_tau_s
    return IsolationModel(
        dm.m, dm.a1, dm.a2, dm.b, dm.beta, dm.v01, dm.v02, dm.cl, dm.g / ki_apv, dm.ps, dm.pr,
        dm.a_f, params.coulomb_velocity_mps, orifice_reg_pa, period_s / (tau + period_s), tau,
        math.exp(-period_s / params.window_s), math.exp(-period_s / params.change_window_s),
        params.change_window_s, params.change_ratio, params.min_data_s, params.warmup_s,
        params.persistence_s,
        params.min_flow_lpm / M3PS_TO_LPM, params.min_explained, params.min_rss_ratio,
        params.min_force_offset_n, params.min_bias_fit, params.min_excitation_n,
        params.min_unknown_flow_lpm / M3PS_TO_LPM, params.min_friction_change,
        params.unknown_persistence_s, params.cavitation_margin_pa, period_s, load_bound_n)


def model_for_scenario(scenario: Scenario,
                       params: Optional[IsolationParams] = None) -> IsolationModel:
    """:func:`make_model` of a :class:`~hydro_ftc.core.params.Scenario` with its
    ``isolation.*`` parameters (or ``params``)."""
    from .controller import DesignModel
    return model_for_design(DesignModel.for_scenario(scenario), scenario, params)


def model_for_design(dm: DesignModel, scenario: Scenario,
                     params: Optional[IsolationParams] = None) -> IsolationModel:
    """:func:`model_for_scenario` from the design model ``dm`` already built for ``scenario``
    (:func:`hydro_ftc.core.engine.loop_config`: one design model per run)."""
    return make_model(dm, scenario.plant.ki_apv,
                      scenario.isolation if params is None else params,
                      scenario.sim.control_period_s, scenario.design.delta_d_n,
                      scenario.plant.orifice_reg_pa)


def initial_isolation_state() -> np.ndarray:
    """The state before the first sample (decision ``none``)."""
    return np.zeros(N_STATE)


def _sqrt_pos(x: float, reg: float) -> float:
    """sqrt(max(x, 0)) with the finite slope x / sqrt(reg) below reg (as the plant's orifice)."""
    if x >= reg:
        return math.sqrt(x)
    if x <= 0.0:
        return 0.0
    return x / math.sqrt(reg)


def flow_regressors(im: IsolationModel, xv: float, p1: float, p2: float) -> tuple:
    """(Q1, Q2) of the design model and the regressors (phi1, phi2) of the 7 flow hypotheses
    (:data:`FLOW_HYPOTHESES` order) at one sample: a flat tuple of 16 floats."""
    kq, ps, pr, reg, cl = im.kq, im.ps, im.pr, im.reg, im.cl
    pl = p1 - p2
    s = math.sqrt(abs(pl))
    if pl < 0.0:
        s = -s
    d1s = math.sqrt(max(ps - p1, reg))   # supply edge of chamber 1
    d2s = math.sqrt(max(ps - p2, reg))
    d1r = math.sqrt(max(p1 - pr, reg))   # return edge
    d2r = math.sqrt(max(p2 - pr, reg))
    if xv >= 0.0:
        q1 = kq * xv * _sqrt_pos(ps - p1, reg)
        q2 = kq * xv * _sqrt_pos(p2 - pr, reg)
        sup1 = -kq * xv / (2.0 * d1s)
        sup2 = 0.0
        dq1 = -kq * xv / (2.0 * d1s)     # dQ1/dP1
        dq2 = kq * xv / (2.0 * d2r)      # dQ2/dP2
    else:
        q1 = kq * xv * _sqrt_pos(p1 - pr, reg)
        q2 = kq * xv * _sqrt_pos(ps - p2, reg)
        sup1 = 0.0
        sup2 = kq * xv / (2.0 * d2s)
        dq1 = kq * xv / (2.0 * d1r)
        dq2 = -kq * xv / (2.0 * d2s)
    return (q1, q2,
            -s, s,                                            # internal_leak
            -_sqrt_pos(p1 - pr, reg), 0.0,                    # external_leak_a
            0.0, -_sqrt_pos(p2 - pr, reg),                    # external_leak_b
            sup1, sup2,                                       # supply_drop
            q1, -q2,                                          # valve_gain
            cl - dq1, -cl,                                    # p1_bias
            -cl, cl + dq2)                                    # p2_bias


def friction_regressor_n(im: IsolationModel, v: float) -> float:
    """B v + A_f sgn(v), the design model's viscous and Coulomb friction (2)-(3) in their
    physical form, sgn smoothed as tanh(v / ``coulomb_velocity_mps``).

    Not the controller's S_f of (13): atan(s v) tends to pi/2, so A_f S_f(v) is 1.57 A_f at
    speed - a control-design surrogate, not the friction level. Fitted against it, a healthy
    actuator showed c1 = -0.22 and a friction x1.7 only c1 = 0.33 (below the 0.4 floor); against
    B v + A_f sgn(v) the healthy c1 is 0.00 and x1.7 gives 0.69: c1 estimates scale - 1."""
    return im.b * v + im.a_f * math.tanh(v / im.coulomb_velocity)


def isolation_update(im: IsolationModel, st: np.ndarray, t_s: float, y: float, v: float,
                     p1: float, p2: float, xv: float) -> int:
    """Advance the isolation state ``st`` (in place) by one measured sample; the decision code
    (index of :data:`CLASSES`) in force after it.

    The steps: the relations' algebraic terms at t_k, :func:`_mark_outside_model`, the filters
    (:func:`_start_filters` at the first sample, then :func:`_filter_sample`: r1, r2, rf at
    t_k - T/2), :func:`_held_out` (warm-up, after a sample outside the model), the change-point
    test (:func:`_change_point`, :func:`_restart_sums`), :func:`_accumulate` (the sums) and,
    once they hold ``min_data_s`` of data, :func:`classify` and :func:`_persist` (the
    decision)."""
    reg = flow_regressors(im, xv, p1, p2)
    fterm = im.a1 * p1 - im.a2 * p2 - friction_regressor_n(im, v)
    g1 = im.a1 * v + im.cl * (p1 - p2) - reg[0]
    g2 = -im.a2 * v - im.cl * (p1 - p2) + reg[1]
    phif = friction_regressor_n(im, v)
    _mark_outside_model(im, st, t_s, p1, p2)
    if not st[CLK_STARTED] > 0.5:
        _start_filters(st, t_s, p1, p2, v, g1, g2, fterm, phif, reg)
        return int(st[DEC_CLASS])
    r1, r2, rf, phf = _filter_sample(im, st, y, p1, p2, v, g1, g2, fterm, phif, reg)
    if _held_out(im, st, t_s):
        return int(st[DEC_CLASS])
    if _change_point(im, st, r1, r2, rf, phf):
        _restart_sums(st, t_s)
    _accumulate(im, st, r1, r2, rf, phf)
    if st[SUM_W] * im.period_s < im.min_data_s:
        return int(st[DEC_CLASS])      # too few samples since a restart: no new decision
    return _persist(im, st, t_s, classify(im, st))


def _mark_outside_model(im: IsolationModel, st: np.ndarray, t_s: float, p1: float,
                        p2: float) -> None:
    """Count a sample with a chamber at P_r (cavitation) or P_s: outside the model (4), the
    relations do not hold there; the sample and the next 5 tau (the filters' memory) are not
    used (:func:`_held_out`)."""
    margin = im.cavitation_margin_pa
    if p1 < im.pr + margin or p2 < im.pr + margin or p1 > im.ps - margin \
            or p2 > im.ps - margin:
        st[CLK_OUTSIDE_SAMPLES] += 1.0
        st[CLK_OUTSIDE] = t_s


def _start_filters(st: np.ndarray, t_s: float, p1: float, p2: float, v: float, g1: float,
                   g2: float, fterm: float, phif: float, reg: tuple) -> None:
    """The first sample: the filters start at its values."""
    st[CLK_STARTED] = 1.0
    st[CLK_START] = t_s
    st[FILT_P1], st[FILT_P2], st[FILT_V] = p1, p2, v
    st[FILT_G1], st[FILT_G2], st[FILT_FORCE], st[FILT_FRICTION] = g1, g2, fterm, phif
    for j in range(N_PHI):
        st[PHI + j] = reg[2 + j]


def _filter_sample(im: IsolationModel, st: np.ndarray, y: float, p1: float, p2: float,
                   v: float, g1: float, g2: float, fterm: float, phif: float,
                   reg: tuple) -> tuple:
    """Advance the state-variable filter by one sample; ``(r1, r2, rf, phi_f)`` of the filtered
    relations at t_k - T/2, and the regressors at that instant at :data:`PHI_MID`.

    The filtered derivatives are backward differences over [t_k-1, t_k] (centred at
    t_k - T/2); the algebraic terms are taken at the same instant, the mean of their filtered
    values at k-1 and k (trapezoid): half a sample matters when the spool moves fast
    (saturated, chattering command)."""
    alpha = im.alpha
    f = st
    p1f_old, p2f_old, vf_old = f[FILT_P1], f[FILT_P2], f[FILT_V]
    f[FILT_P1] += alpha * (p1 - f[FILT_P1])
    f[FILT_P2] += alpha * (p2 - f[FILT_P2])
    f[FILT_V] += alpha * (v - f[FILT_V])
    inc = alpha * (g1 - f[FILT_G1])
    f[FILT_G1] += inc
    a_g1 = f[FILT_G1] - 0.5 * inc
    inc = alpha * (g2 - f[FILT_G2])
    f[FILT_G2] += inc
    a_g2 = f[FILT_G2] - 0.5 * inc
    inc = alpha * (fterm - f[FILT_FORCE])
    f[FILT_FORCE] += inc
    a_ft = f[FILT_FORCE] - 0.5 * inc
    inc = alpha * (phif - f[FILT_FRICTION])
    f[FILT_FRICTION] += inc
    phf = f[FILT_FRICTION] - 0.5 * inc
    T = im.period_s
    dp1 = (f[FILT_P1] - p1f_old) / T
    dp2 = (f[FILT_P2] - p2f_old) / T
    dv = (f[FILT_V] - vf_old) / T
    v1 = im.v01 + im.a1 * y
    v2 = im.v02 - im.a2 * y
    r1 = v1 / im.beta * dp1 + a_g1
    r2 = v2 / im.beta * dp2 + a_g2
    rf = a_ft - im.m * dv
    for j in range(N_PHI):
        inc = alpha * (reg[2 + j] - st[PHI + j])
        st[PHI + j] += inc
        st[PHI_MID + j] = st[PHI + j] - 0.5 * inc
    return r1, r2, rf, phf


def _held_out(im: IsolationModel, st: np.ndarray, t_s: float) -> bool:
    """No sums at this sample: the filters settle (``warmup_s`` after the first sample) or
    forget a sample outside the model (for 5 tau after it)."""
    return t_s - st[CLK_START] < im.warmup_s or (
        st[CLK_OUTSIDE_SAMPLES] > 0.0 and t_s - st[CLK_OUTSIDE]
        <= 5.0 * im.filter_tau_s)


def _change_point(im: IsolationModel, st: np.ndarray, r1: float, r2: float, rf: float,
                  phf: float) -> bool:
    """Whether the sums restart at this sample (the window-restart form of the GLR with unknown
    change time [3]), so that the fit sees one fault state only.

    The continuity residual's short-memory level (``change_window_s``) against the window's: a
    jump up or down by ``change_ratio`` in energy (a fault appearing, growing abruptly or
    ending). The same for the force relation: the short-memory mean of its prediction error
    under the current fit (c0 + c1 phi_f) against change_ratio x min_force_offset_n - a load
    step or an abrupt friction change moves rf without moving the flows; mixing before and
    after in one fit otherwise reads a load step as a friction change for a second."""
    T = im.period_s
    ch, w = st, st[SUM_W]
    e_new = r1 * r1 + r2 * r2
    ch[CHANGE_FLOW_E] = im.lam_fast * ch[CHANGE_FLOW_E] + e_new
    ch[CHANGE_FLOW_W] = im.lam_fast * ch[CHANGE_FLOW_W] + 1.0
    fast = ch[CHANGE_FLOW_E] / ch[CHANGE_FLOW_W]
    slow = st[SUM_R] / w if w > 0.0 else 0.0
    level = im.min_flow * im.min_flow
    restart = w * T >= im.change_window_s and ch[CHANGE_FLOW_W] * T >= 0.5 * im.change_window_s \
        and ((fast >= level and fast > im.change_ratio * slow)
             or (slow >= level and slow > im.change_ratio * fast))
    if not restart and w * T >= im.min_data_s:
        c0, c1, _, _ = force_statistics(im, st)
        if c0 != 0.0 or c1 != 0.0:
            ch[CHANGE_FORCE_E] = im.lam_fast * ch[CHANGE_FORCE_E] + (rf - c0 - c1 * phf)
            ch[CHANGE_FORCE_W] = im.lam_fast * ch[CHANGE_FORCE_W] + 1.0
            restart = ch[CHANGE_FORCE_W] * T >= im.change_window_s and \
                abs(ch[CHANGE_FORCE_E] / ch[CHANGE_FORCE_W]) >= \
                im.change_ratio * im.min_force_offset_n
    return restart


def _restart_sums(st: np.ndarray, t_s: float) -> None:
    """Forget the sums of the fits and the force relation's short-memory error at ``t_s``."""
    for j in range(SUM_W, SUM_END):
        st[j] = 0.0
    st[CHANGE_FORCE_E] = 0.0
    st[CHANGE_FORCE_W] = 0.0
    st[CLK_RESTART] = t_s


def _accumulate(im: IsolationModel, st: np.ndarray, r1: float, r2: float, rf: float,
                phf: float) -> None:
    """One sample into the exponentially weighted sums (memory ``window_s``) of the flow
    hypotheses, of the flow-class pairs and of the force fit (the regressors at the instant of
    r1, r2: :data:`PHI_MID`)."""
    lam = im.lam
    s = st
    m = PHI_MID
    s[SUM_W] = lam * s[SUM_W] + 1.0                          # sum w
    s[SUM_R] = lam * s[SUM_R] + r1 * r1 + r2 * r2            # R
    for h in range(N_FLOW):
        f1 = s[m + 2 * h]
        f2 = s[m + 2 * h + 1]
        s[SUM_S + h] = lam * s[SUM_S + h] + r1 * f1 + r2 * f2          # S_h
        s[SUM_F + h] = lam * s[SUM_F + h] + f1 * f1 + f2 * f2          # F_h
    n = SUM_CROSS
    for i in range(5):
        for j in range(i + 1, 5):
            s[n] = lam * s[n] + s[m + 2 * i] * s[m + 2 * j] + s[m + 2 * i + 1] * s[m + 2 * j + 1]
            n += 1
    s[SUM_PHI] = lam * s[SUM_PHI] + phf              # sum w phi_f
    s[SUM_PHI2] = lam * s[SUM_PHI2] + phf * phf
    s[SUM_RF] = lam * s[SUM_RF] + rf
    s[SUM_RF_PHI] = lam * s[SUM_RF_PHI] + rf * phf
    s[SUM_RF2] = lam * s[SUM_RF2] + rf * rf


def _persist(im: IsolationModel, d: np.ndarray, t_s: float, cand: int) -> int:
    """The decision (in the state ``d``) after this sample's candidate ``cand``: a
    candidate becomes the decision once it has held ``persistence_s`` (unknown:
    ``unknown_persistence_s``); candidates other than the decision for
    ``unknown_persistence_s``, none holding long enough, give unknown. The class in force."""
    T = im.period_s
    if cand == int(d[DEC_CLASS]):
        d[DEC_CANDIDATE_SINCE] = -1.0
        d[DEC_CANDIDATE] = cand
        d[DEC_DISAGREE_SINCE] = -1.0
    else:
        if int(d[DEC_CANDIDATE]) != cand or d[DEC_CANDIDATE_SINCE] < 0.0:
            d[DEC_CANDIDATE] = cand
            d[DEC_CANDIDATE_SINCE] = t_s
        if d[DEC_DISAGREE_SINCE] < 0.0:
            d[DEC_DISAGREE_SINCE] = t_s
        hold = im.unknown_persistence_s if cand == UNKNOWN else im.persistence_s
        held = t_s - d[DEC_CANDIDATE_SINCE] >= hold - 0.5 * T
        if not held and cand != NONE and \
                t_s - d[DEC_DISAGREE_SINCE] >= im.unknown_persistence_s - 0.5 * T:
            # candidates other than the decision for unknown_persistence_s, none of them
            # holding long enough to be decided (e.g. unknown and internal_leak alternating
            # with a likelihood ratio around min_rss_ratio): no single class fits - unknown
            cand = UNKNOWN
            held = True
        if held:
            d[DEC_CLASS] = cand
            d[DEC_DISAGREE_SINCE] = -1.0
            d[DEC_AT] = t_s                        # time of the decision
            if d[DEC_FIRST] <= 0.0 and cand != NONE:
                d[DEC_FIRST] = t_s                 # first time anything was isolated
            d[DEC_CANDIDATE_SINCE] = -1.0
    return int(d[DEC_CLASS])


def flow_statistics(st: np.ndarray, h: int) -> tuple:
    """(theta_h, e_h, rms flow of theta_h phi_h in m^3/s) of flow hypothesis ``h``."""
    w = st[SUM_W]
    R = st[SUM_R]
    S = st[SUM_S + h]
    F = st[SUM_F + h]
    if F <= 0.0 or R <= 0.0 or w <= 0.0:
        return 0.0, 0.0, 0.0
    theta = S / F
    return theta, S * S / (F * R), abs(theta) * math.sqrt(F / w)


def force_statistics(im: IsolationModel, st: np.ndarray) -> tuple:
    """(c0 force offset N, c1 relative friction change, R^2 of the fit, rms rf N); c0 = c1 = 0
    while the design friction B v + A_f S_f(v) varies by less than ``min_excitation_n`` RMS
    over the window (the load hardly moves: offset and friction cannot be told apart)."""
    w = st[SUM_W]
    s1, sff, sr, srf, srr = st[SUM_PHI], st[SUM_PHI2], st[SUM_RF], st[SUM_RF_PHI], st[SUM_RF2]
    det = w * sff - s1 * s1
    if w <= 0.0 or det <= 1e-12 * max(w * sff, 1e-300):
        return 0.0, 0.0, 0.0, 0.0
    if sff / w - (s1 / w) ** 2 < im.min_excitation_n ** 2:
        return 0.0, 0.0, 0.0, math.sqrt(max(srr, 0.0) / w)   # too little motion to tell
    c0 = (sff * sr - s1 * srf) / det
    c1 = (w * srf - s1 * sr) / det
    explained = c0 * sr + c1 * srf
    r2 = explained / srr if srr > 0.0 else 0.0
    return c0, c1, r2, math.sqrt(max(srr, 0.0) / w)


def pair_statistics(st: np.ndarray, i: int, j: int) -> tuple:
    """(theta_i, theta_j, e_ij, rms flow i, rms flow j in m^3/s) of the two-fault hypothesis
    "classes i and j at once" (i < j < 5): the least-squares fit of both regressors together,
    e_ij its share of the continuity residual energy; all 0 when the two are collinear."""
    w = st[SUM_W]
    R = st[SUM_R]
    n = SUM_CROSS
    for a in range(5):
        for c in range(a + 1, 5):
            if a == i and c == j:
                break
            n += 1
        else:
            continue
        break
    Si, Sj = st[SUM_S + i], st[SUM_S + j]
    Fi, Fj = st[SUM_F + i], st[SUM_F + j]
    C = st[n]
    det = Fi * Fj - C * C
    if w <= 0.0 or R <= 0.0 or det <= 1e-3 * Fi * Fj:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    ti = (Fj * Si - C * Sj) / det
    tj = (Fi * Sj - C * Si) / det
    return ti, tj, (ti * Si + tj * Sj) / R, abs(ti) * math.sqrt(Fi / w), \
        abs(tj) * math.sqrt(Fj / w)


def best_pair(im: IsolationModel, st: np.ndarray) -> tuple:
    """(i, j, e_ij) of the two-fault hypothesis that explains most, among the pairs whose both
    sizes are physical (leak coefficients and supply drop > 0) and both flows >=
    ``min_flow``; (-1, -1, 0) if none."""
    bi = -1
    bj = -1
    be = 0.0
    for i in range(5):
        for j in range(i + 1, 5):
            ti, tj, e, qi, qj = pair_statistics(st, i, j)
            if (i <= 3 and ti <= 0.0) or (j <= 3 and tj <= 0.0):
                continue
            if qi < im.min_flow or qj < im.min_flow:
                continue
            if e > be:
                bi = i
                bj = j
                be = e
    return bi, bj, be


def flow_candidate(im: IsolationModel, st: np.ndarray) -> tuple:
    """(class code, best h or -1, e_best, e_second) of the flow relations.

    A single class that passes its tests is still ``unknown`` when a *pair* of classes
    explains the residual better by the same likelihood-ratio margin
    ((1 - e_best) >= ``min_rss_ratio`` (1 - e_pair), :func:`best_pair`): two faults at once
    (the single-fault bank would otherwise name the larger one - an internal leak with a
    valve-gain loss read as a valve-gain loss)."""
    best = -1
    e_best = 0.0
    e_second = 0.0
    for h in range(5):            # the bias hypotheses only name the sensor (bias_sensor)
        theta, e, flow = flow_statistics(st, h)
        if h <= 3 and theta <= 0.0:
            e = 0.0               # leak coefficients and a supply drop are positive
        if e > e_best:
            e_second = e_best
            e_best = e
            best = h
        elif e > e_second:
            e_second = e
    w = st[SUM_W]
    rms = math.sqrt(st[SUM_R] / w) if w > 0.0 else 0.0
    if best >= 0:
        theta, e, flow = flow_statistics(st, best)
        if flow >= im.min_flow and e_best >= im.min_explained and \
                (1.0 - e_second) >= im.min_rss_ratio * (1.0 - e_best):
            pi, pj, e_pair = best_pair(im, st)
            if pi >= 0 and (1.0 - e_best) >= im.min_rss_ratio * (1.0 - e_pair):
                return UNKNOWN, best, e_best, e_second
            if best == 0:
                return INTERNAL_LEAK, best, e_best, e_second
            if best == 1:
                return EXTERNAL_LEAK_A, best, e_best, e_second
            if best == 2:
                return EXTERNAL_LEAK_B, best, e_best, e_second
            if best == 3:
                return SUPPLY_DROP, best, e_best, e_second
            return VALVE_GAIN, best, e_best, e_second
    if rms >= im.min_unknown_flow:
        return UNKNOWN, best, e_best, e_second
    return NONE, best, e_best, e_second


def bias_sensor(im: IsolationModel, st: np.ndarray, c0: float) -> tuple:
    """Which sensor a force offset ``c0`` comes from: (class code, J1, J2) as shares of the
    continuity residual energy R: J_i = the reduction of R under b1 = c0/A1 (P1) or
    b2 = -c0/A2 (P2), divided by R (1 = the predicted signature explains all of it). The
    better fit names the sensor; if neither reaches ``min_bias_fit`` the offset is not
    confirmed by the flows (code NONE: a load change or a transient, not a sensor)."""
    R = st[SUM_R]
    if R <= 0.0:
        return NONE, 0.0, 0.0
    b1 = c0 / im.a1
    b2 = -c0 / im.a2
    j1 = (2.0 * b1 * st[SUM_S + 5] - b1 * b1 * st[SUM_F + 5]) / R
    j2 = (2.0 * b2 * st[SUM_S + 6] - b2 * b2 * st[SUM_F + 6]) / R
    if max(j1, j2) < im.min_bias_fit:
        return NONE, j1, j2
    return (P1_BIAS if j1 >= j2 else P2_BIAS), j1, j2


def classify(im: IsolationModel, st: np.ndarray) -> int:
    """The candidate class of the current sums (before persistence).

    Single-fault logic over the two channels (flows r1, r2; force rf):

    * a friction change |c1| >= ``min_friction_change`` names friction - unless the force
      offset |c0| also passes ``min_force_offset_n`` and is a pressure bias or beyond the load
      bound (friction has no offset: two faults, ``unknown``);
    * else a force offset |c0| >= ``min_force_offset_n`` is a pressure bias if the predicted
      continuity signature of that bias explains >= ``min_bias_fit`` of the flow residual
      (:func:`bias_sensor`); then, if the flows name a class too, the bias wins when its
      signature explains the flows at least as well as that class and at least
      ``min_explained`` (one fault explaining both channels beats one that explains only the
      flows: a P2 bias of -3e5 Pa left 0.7 L/min that an external leak of chamber 2 explained
      83 %, the bias 100 %);
    * a force offset the flows do not confirm is the external load F_e when |c0| <=
      ``load_bound_n`` (delta_d of the robust design, (20b): the bounded disturbance the
      design model carries, so the healthy model - estimated, shown in the evidence, never a
      fault); beyond it ``unknown``: a force the design model does not have (a load step out
      of the bound, a mechanical fault), not a sensor;
    * flow and force channels naming different classes: ``unknown`` (two faults, or one
      outside the classes)."""
    flow_cls, h, e_best, e_second = flow_candidate(im, st)
    c0, c1, r2, rms_f = force_statistics(im, st)
    force_cls = NONE
    fr = abs(c1) / im.min_friction_change
    sensor, j, load = offset_source(im, st, c0, c1, flow_cls, e_best)
    beyond = abs(load) > im.load_bound_n + im.min_force_offset_n
    if fr >= 1.0:
        # friction scales B v + A_f sgn(v): it leaves no offset; an offset as well is a
        # second fault (a bias, a load beyond the bound) - unknown; a load within the bound
        # is the healthy model's
        force_cls = UNKNOWN if sensor != NONE or beyond else FRICTION
    elif sensor != NONE:
        if flow_cls != NONE and j >= e_best and j >= im.min_explained:
            return UNKNOWN if beyond else sensor   # the bias explains both channels
        force_cls = UNKNOWN if beyond else sensor
    elif beyond:
        force_cls = UNKNOWN      # a force offset the flows do not confirm, beyond delta_d
    if force_cls == NONE or flow_cls == NONE:
        return flow_cls if force_cls == NONE else force_cls
    return UNKNOWN               # flow and force name different faults


def offset_source(im: IsolationModel, st: np.ndarray, c0: float, c1: float, flow_cls: int,
                  e_best: float) -> tuple:
    """Where the force offset c0 comes from: (bias class code or NONE, its fit, the external
    load F_e in N).

    * A pressure bias alone: its predicted continuity signature (b1 = c0/A1 or b2 = -c0/A2)
      explains >= ``min_bias_fit`` of the flow residual (:func:`bias_sensor`) and, if the
      flows name a class, at least as much as that class; the load is 0.
    * A pressure bias under a load: the flows' own bias estimate (the p1_bias / p2_bias flow
      hypotheses: the bias is in the measured pressures the relations use, so the flows see it
      whatever the force) explains >= ``min_bias_fit`` of the residual and at least as much
      as every flow class, and its force A1 b1 (or -A2 b2) is >= ``min_force_offset_n``; the
      load is the rest, c0 - A1 b1. Only while the force fit is on (enough motion).
    * Else no bias: the whole offset is the load, c0.

    A load within ``load_bound_n`` (delta_d, (20b)) is the healthy model's; beyond it by more
    than ``min_force_offset_n`` (the force fit's resolution) it is ``unknown``
    (:func:`classify`)."""
    if abs(c0) >= im.min_force_offset_n:
        sensor, j1, j2 = bias_sensor(im, st, c0)
        j = j1 if sensor == P1_BIAS else j2
        if sensor != NONE and (flow_cls == NONE or j >= e_best):
            return sensor, j, 0.0
        # (a flow class the flows name explains them better than this bias: the offset is
        # taken as the load - one fault and a load, not two faults)
    if c0 != 0.0 or c1 != 0.0:
        t1, e1, _ = flow_statistics(st, 5)
        t2, e2, _ = flow_statistics(st, 6)
        code, e, f = P1_BIAS, e1, im.a1 * t1
        if e2 > e1:
            code, e, f = P2_BIAS, e2, -im.a2 * t2
        if e >= im.min_bias_fit and e >= e_best and abs(f) >= im.min_force_offset_n:
            return code, e, c0 - f
    return NONE, 0.0, c0


def explanation(im: IsolationModel, st: np.ndarray) -> str:
    """Why :func:`classify` gives its candidate, in one sentence with the numbers (for the
    evidence; the same rules as :func:`classify`)."""
    flow_cls, h, e_best, e_second = flow_candidate(im, st)
    c0, c1, r2, rms_f = force_statistics(im, st)
    _, j1, j2 = bias_sensor(im, st, c0)
    sensor, j, load = offset_source(im, st, c0, c1, flow_cls, e_best)
    beyond = abs(load) > im.load_bound_n + im.min_force_offset_n
    w = st[SUM_W]
    rms = math.sqrt(st[SUM_R] / w) * M3PS_TO_LPM if w > 0.0 else 0.0
    best = FLOW_HYPOTHESES[h] if h >= 0 else 'none'
    flow_txt = (f'flows: {CLASSES[flow_cls]} (best {best} explains {e_best:.2f} of the '
                f'{rms:.3g} L/min continuity residual, runner-up {e_second:.2f})')
    force_txt = f'force: offset {c0:.3g} N, friction change {c1:+.3g}'
    if sensor != NONE and load != 0.0:
        force_txt += (f', of it {c0 - load:.3g} N the {CLASSES[sensor]} the flows estimate '
                      f'(explaining {j:.2f}) and {load:.3g} N the external load')
    if abs(load) >= im.min_force_offset_n and not beyond:
        force_txt += (f' (a load of {load:.3g} N within the design bound delta_d = '
                      f"{im.load_bound_n:g} N: the healthy model's)")
    cand = classify(im, st)
    if cand == UNKNOWN:
        pi, pj, e_pair = best_pair(im, st)
        if abs(c1) >= im.min_friction_change and abs(c0) >= im.min_force_offset_n \
                and (sensor != NONE or beyond):
            return (f'unknown: a friction change {c1:+.3g} and a force offset {c0:.3g} N at '
                    f'once (friction leaves no offset; the offset is a pressure bias or a load '
                    f'beyond delta_d = {im.load_bound_n:g} N): two faults; {flow_txt}')
        if flow_cls == UNKNOWN and h >= 0 and pi >= 0 and e_best >= im.min_explained and \
                (1.0 - e_best) >= im.min_rss_ratio * (1.0 - e_pair):
            return (f'unknown: two faults at once - {FLOW_HYPOTHESES[pi]} and '
                    f'{FLOW_HYPOTHESES[pj]} together explain {e_pair:.3f} of the continuity '
                    f'residual, the best single class ({best}) {e_best:.3f}; {flow_txt}; '
                    f'{force_txt}')
        if beyond:
            what = ('that the flows do not confirm as a pressure bias (bias fits P1 '
                    f'{j1:.2f}, P2 {j2:.2f} < {im.min_bias_fit:g})' if sensor == NONE else
                    f'of which {load:.3g} N is not the {CLASSES[sensor]}')
            return (f'unknown: a force offset of {c0:.3g} N {what}, beyond the load bound '
                    f'delta_d = {im.load_bound_n:g} N: a force the model does not have, e.g. '
                    f'a load step out of the design bound; {flow_txt}')
        if flow_cls == UNKNOWN:
            return (f'unknown: {rms:.3g} L/min of continuity residual (>= '
                    f'{im.min_unknown_flow * M3PS_TO_LPM:g}) that no single class explains; '
                    f'{flow_txt}; {force_txt}')
        return (f'unknown: the two channels name different faults (two faults at once, or '
                f'one outside the classes); {flow_txt}; {force_txt}')
    return f'{CLASSES[cand]}: {flow_txt}; {force_txt}'


def load_estimate_n(im: IsolationModel, st: np.ndarray) -> Optional[float]:
    """The external load F_e the stage estimates, N (:func:`offset_source`): the force offset
    c0 of the force fit less the force of a pressure bias the flows confirm (0.0 for a bias
    alone); None while the force fit is off (too little motion, ``min_excitation_n``: c0 is
    not estimated). Within ``load_bound_n`` (delta_d) it is part of the healthy model; beyond
    it by more than ``min_force_offset_n`` the stage says ``unknown`` (:func:`classify`)."""
    c0, c1, _, _ = force_statistics(im, st)
    if c0 == 0.0 and c1 == 0.0:
        return None
    flow_cls, _, e_best, _ = flow_candidate(im, st)
    return float(offset_source(im, st, c0, c1, flow_cls, e_best)[2])


def decision(st: np.ndarray) -> tuple:
    """(class code, time it was decided s, first time anything was isolated s or nan)."""
    first = st[DEC_FIRST] if st[DEC_FIRST] > 0.0 else math.nan
    return int(st[DEC_CLASS]), st[DEC_AT], first


def evidence(im: IsolationModel, st: np.ndarray) -> Dict[str, object]:
    """The decision and the numbers behind it (JSON-ready): per flow hypothesis its estimated
    size, explained share and RMS flow; the force fit; the thresholds they were held to."""
    code, t_dec, t_first = decision(st)
    flow_cls, h, e_best, e_second = flow_candidate(im, st)
    c0, c1, r2, rms_f = force_statistics(im, st)
    w = st[SUM_W]
    rms = math.sqrt(st[SUM_R] / w) if w > 0.0 else 0.0
    hyps = {}
    for i, name in enumerate(FLOW_HYPOTHESES):
        theta, e, flow = flow_statistics(st, i)
        hyps[name] = {'estimate': theta, 'unit': FLOW_UNITS[i], 'explained': e,
                      'rms_flow_lpm': flow * M3PS_TO_LPM}
    sensor, j1, j2 = bias_sensor(im, st, c0)
    load = load_estimate_n(im, st)
    if code == INTERNAL_LEAK:
        fault_size = {'ct_m3ps_sqrtpa': hyps['internal_leak']['estimate']}
    elif code == VALVE_GAIN:
        fault_size = {'valve_gain_scale': 1.0 + hyps['valve_gain']['estimate']}
    elif code == SUPPLY_DROP:
        fault_size = {'supply_drop_pa': hyps['supply_drop']['estimate']}
    elif code == EXTERNAL_LEAK_A:
        fault_size = {'ext_leak_a_ct': hyps['external_leak_a']['estimate']}
    elif code == EXTERNAL_LEAK_B:
        fault_size = {'ext_leak_b_ct': hyps['external_leak_b']['estimate']}
    elif code == P1_BIAS:         # the offset less the load (offset_source)
        fault_size = {'p1_bias_pa': (c0 - (load or 0.0)) / im.a1}
    elif code == P2_BIAS:
        fault_size = {'p2_bias_pa': -(c0 - (load or 0.0)) / im.a2}
    elif code == FRICTION:
        fault_size = {'friction_scale': 1.0 + c1}
    else:
        fault_size = {}
    return {
        'class': CLASSES[code], 'decided_at_s': t_dec, 'first_isolation_s': t_first,
        'candidate': CLASSES[classify(im, st)] if w > 0.0 else 'none',
        'fault_size': fault_size,
        'confidence': confidence(im, st),
        'flow': {'best': FLOW_HYPOTHESES[h] if h >= 0 else None, 'explained_best': e_best,
                 'explained_second': e_second, 'rms_residual_lpm': rms * M3PS_TO_LPM,
                 'min_flow_lpm': im.min_flow * M3PS_TO_LPM, 'min_explained': im.min_explained,
                 'rss_ratio': (1.0 - e_second) / max(1.0 - e_best, 1e-12),
                 'min_rss_ratio': im.min_rss_ratio, 'hypotheses': hyps,
                 'best_pair': _pair_evidence(im, st)},
        'force': {'offset_n': c0, 'friction_change': c1, 'r_squared': r2, 'rms_residual_n': rms_f,
                  'min_force_offset_n': im.min_force_offset_n,
                  'min_friction_change': im.min_friction_change,
                  'bias_fit_p1': j1, 'bias_fit_p2': j2, 'bias_sensor': CLASSES[sensor],
                  'load_n': load, 'load_bound_n': im.load_bound_n,
                  'load_within_bound': (None if load is None else
                                        abs(load) <= im.load_bound_n + im.min_force_offset_n)},
        'cavitation_samples': int(st[CLK_OUTSIDE_SAMPLES]),
        'explanation': explanation(im, st) if w > 0.0 else 'no data yet',
    }


def _pair_evidence(im: IsolationModel, st: np.ndarray) -> Optional[Dict[str, object]]:
    """The best two-fault hypothesis (:func:`best_pair`) for the evidence, or None."""
    i, j, e = best_pair(im, st)
    if i < 0:
        return None
    ti, tj, _, qi, qj = pair_statistics(st, i, j)
    return {'classes': [FLOW_HYPOTHESES[i], FLOW_HYPOTHESES[j]], 'explained': e,
            'estimates': [ti, tj], 'units': [FLOW_UNITS[i], FLOW_UNITS[j]],
            'rms_flow_lpm': [qi * M3PS_TO_LPM, qj * M3PS_TO_LPM]}


def confidence(im: IsolationModel, st: np.ndarray) -> float:
    """A number in [0, 1] for the decision: for a flow class e_best - e_second (the share of the
    continuity residual energy it explains beyond the runner-up); for a force class the R^2 of
    the force fit; for none 1 - (largest test ratio; the force offset is the external load,
    held to its bound delta_d + ``min_force_offset_n``), for unknown 0."""
    code = decision(st)[0]
    if code == UNKNOWN:
        return 0.0
    if code in (FRICTION, P1_BIAS, P2_BIAS):
        return max(0.0, min(1.0, force_statistics(im, st)[2]))
    if code == NONE:
        c0, c1, _, _ = force_statistics(im, st)
        load = load_estimate_n(im, st)
        off = (abs(c0) / im.min_force_offset_n if load is None
               else abs(load) / (im.load_bound_n + im.min_force_offset_n))
        ratio = max(off, abs(c1) / im.min_friction_change)
        return max(0.0, 1.0 - ratio)
    _, _, e_best, e_second = flow_candidate(im, st)
    return max(0.0, min(1.0, e_best - e_second))


def adaptation_flag(i_m: bool, fault_class: int, isolated: bool = True) -> bool:
    """The FTC policy: the flag the controller's adaptation law (47) sees
    (``isolated`` = ``design.adapt_on: internal_leak``; False: the paper's I_m alone).

    theta_hat adapts while I_m = 1 *and* the isolation names an internal leak - or nothing
    yet (``none``: the first ~0.5-1 s after the detection, where (47) runs as in the paper) -
    or cannot decide (``unknown``: two faults, a load beyond the bound; an undecided class
    never withholds the adaptation from a leak, so (47) runs as in the paper). For any other
    class the flag is 0: theta_hat is held at its value (no bump in u) and its figure
    theta_hat sqrt|P_L| in L/min is the equivalent internal-leak compensation the controller
    still applies, *not* a leak (docs/isolation.md, "FTC policy")."""
    if not isolated:
        return bool(i_m)
    return bool(i_m) and (fault_class == NONE or fault_class == INTERNAL_LEAK
                          or fault_class == UNKNOWN)


COMPILED_CONSTANTS = {
    'NONE': NONE, 'INTERNAL_LEAK': INTERNAL_LEAK, 'EXTERNAL_LEAK_A': EXTERNAL_LEAK_A,
    'EXTERNAL_LEAK_B': EXTERNAL_LEAK_B, 'SUPPLY_DROP': SUPPLY_DROP, 'P1_BIAS': P1_BIAS,
    'P2_BIAS': P2_BIAS, 'FRICTION': FRICTION, 'VALVE_GAIN': VALVE_GAIN, 'UNKNOWN': UNKNOWN,
    'N_FLOW': N_FLOW, 'N_STATE': N_STATE, 'N_PAIR': N_PAIR, 'N_PHI': N_PHI, 'PHI': PHI,
    'PHI_MID': PHI_MID, 'SUM_END': SUM_END, 'np': np,
    **{name: value for name, value in globals().items()
       if name.startswith(('CLK_', 'FILT_', 'SUM_', 'CHANGE_', 'DEC_')) and isinstance(value, int)}}
"""Module constants the compiled functions read (:mod:`hydro_ftc.core.batch` puts them in the
globals table of the compiled clones)."""


TRUTH_CLASS_FIELDS = (('ct_true', 'internal_leak', 0.0), ('ext_leak_a_ct', 'external_leak_a', 0.0),
                      ('ext_leak_b_ct', 'external_leak_b', 0.0),
                      ('supply_drop_pa', 'supply_drop', 0.0), ('p1_bias_pa', 'p1_bias', 0.0),
                      ('p2_bias_pa', 'p2_bias', 0.0), ('friction_scale', 'friction', 1.0),
                      ('valve_gain_scale', 'valve_gain', 1.0))
"""(truth field, class, value meaning "off") of /hydro/plant_truth."""


def true_fault_class(row: Dict[str, float]) -> str:
    """The class of the fault in force in one truth row (``eta`` > 0): a class name, ``none``,
    or ``multiple`` when more than one class is set."""
    eta = row.get('eta', 0.0)
    if not eta or not math.isfinite(eta) or eta <= 0.0:
        return 'none'
    names = [cls for field, cls, off in TRUTH_CLASS_FIELDS
             if field in row and math.isfinite(row[field]) and row[field] != off]
    if not names:
        return 'none'
    return names[0] if len(names) == 1 else 'multiple'


class IsolationSummary:
    """Streaming per-run isolation figures from trace chunks (``fault_class``, ``i_m``,
    ``t_s`` and the truth fields): ``true_fault_class`` (the fault in force at the last row
    with eta > 0, else ``none``), ``isolated_class`` (the decision at the end of the run),
    ``isolation_time_s`` (when that final decision was reached and held to the end; empty if
    ``none``), ``first_isolation_s`` (first time anything was isolated),
    ``detection_to_isolation_s`` (isolation_time_s - first I_m = 1; empty unless both)."""

    def __init__(self) -> None:
        self.true_class = 'none'
        self.last_code: Optional[int] = None
        self.since: Optional[float] = None
        self.first_isolation: Optional[float] = None
        self.first_detection: Optional[float] = None

    def add(self, chunk: Mapping[str, ArrayLike]) -> None:
        if 'fault_class' not in chunk:
            return
        t = np.asarray(chunk['t_s'], dtype=float)
        codes = np.asarray(chunk['fault_class'], dtype=float)
        i_m = np.asarray(chunk['i_m'], dtype=float) if 'i_m' in chunk else None
        if 'eta' in chunk:
            eta = np.asarray(chunk['eta'], dtype=float)
            on = np.flatnonzero(np.isfinite(eta) & (eta > 0.0))
            if len(on):
                k = on[-1]
                self.true_class = true_fault_class(
                    {f: float(np.asarray(chunk[f])[k]) for f, _, _ in TRUTH_CLASS_FIELDS
                     if f in chunk} | {'eta': float(eta[k])})
        if self.first_detection is None and i_m is not None:
            hit = np.flatnonzero(i_m > 0.5)
            if len(hit):
                self.first_detection = float(t[hit[0]])
        # the rows where the code changes (int() of each finite code, compared as the
        # truncated floats: the same comparisons, without a Python step per row)
        fin = np.flatnonzero(np.isfinite(codes))
        if not len(fin):
            return
        c = np.trunc(codes[fin])
        prev = np.empty_like(c)
        prev[0] = np.nan if self.last_code is None else self.last_code
        prev[1:] = c[:-1]
        changes = fin[c != prev]
        if len(changes):
            self.last_code = int(codes[changes[-1]])
            self.since = float(t[changes[-1]])
            if self.first_isolation is None:
                isolated = changes[np.trunc(codes[changes]) != NONE]
                if len(isolated):
                    self.first_isolation = float(t[isolated[0]])

    def result(self) -> Dict[str, object]:
        code = NONE if self.last_code is None else self.last_code
        name = CLASSES[code] if 0 <= code < len(CLASSES) else 'unknown'
        t_iso = self.since if code != NONE else None
        d2i = (t_iso - self.first_detection if t_iso is not None
               and self.first_detection is not None else None)
        return {'true_fault_class': self.true_class, 'isolated_class': name,
                'isolation_time_s': t_iso, 'first_isolation_s': self.first_isolation,
                'detection_to_isolation_s': d2i}
