"""Nonlinear robust backstepping controller (NRC) and fault-tolerant controller (FTC).

Design model (13)-(19): static valve x_v = k_i u, friction B v + A_f S_f(v), the plant's
nominal physical parameters (identified off-line, Section 3.1). The design model is *not*
the plant: the simulated plant has a valve with dynamics (10), Stribeck friction (3) and
input saturation; that mismatch is part of the experiment.

* :func:`backstepping_errors` - z1, z2, z3 of (24), (26) (shared with the detector).
* :func:`control_law` - the control law (34)-(36) with the adaptation law (47) and the
  discontinuous projection (22), one sample: ``(ControlOutput, ControllerMemory)`` from the
  measured state, the reference and I_m(k-1). The stage around it (the finite-command guard,
  the records) is :func:`hydro_ftc.core.engine.controller_step`, held for a node by
  :class:`hydro_ftc.core.engine.ControllerStage`.
No ROS import.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple, Optional, Protocol, Tuple

from .plant import M3PS_TO_LPM

if TYPE_CHECKING:
    from .params import DesignParams, MismatchParams, PlantParams, Scenario

Reference = Tuple[float, float, float, float]
"""x_1d and its first three derivatives at t."""


def projection(theta_hat: float, rate: float, theta_min: float, theta_max: float) -> float:
    """Discontinuous projection Proj_theta_hat(rate) of eq (22)."""
    if theta_hat >= theta_max and rate > 0.0:
        return 0.0
    if theta_hat <= theta_min and rate < 0.0:
        return 0.0
    return rate


@dataclass(frozen=True)
class DesignModel:
    """Constants of the design model and the control law, precomputed once.

    ``k2`` = k2s1 + k2s2 with k2s2 = delta_d^2 / (4 eps2) (29), ``k3`` = k3s1 + k3s2 with
    k3s2 = delta_q^2 / (4 eps3) (35) (h2 = delta_d^2, h3 = delta_q^2 satisfy (28), (36)).
    """

    m: float
    a1: float
    a2: float
    b: float
    beta: float
    v01: float
    v02: float
    cl: float
    g: float
    ps: float
    pr: float
    u_max: float
    a_f: float
    sf_tanh: bool
    sf_slope: float
    k1: float
    k2s1: float
    k2: float
    k3s1: float
    k3: float
    theta_min: float
    theta_max: float
    gamma: float
    model_acceleration: bool
    adaptive: bool
    adapt_isolated: bool     # design.adapt_on == 'internal_leak' (the isolation gates (47))
    freeze_saturated: bool

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> DesignModel:
        """The design model of a :class:`~hydro_ftc.core.params.Scenario` (with its mismatch)."""
        return cls.from_params(scenario.plant, scenario.design, scenario.mismatch)

    @classmethod
    def from_params(cls, plant: PlantParams, design: DesignParams,
                    mismatch: Optional[MismatchParams] = None) -> DesignModel:
        """Build from :class:`PlantParams` (nominal physics) and :class:`DesignParams`.

        ``mismatch`` (:class:`~hydro_ftc.core.params.MismatchParams`): relative errors of the design
        model, m, B, beta_e, C_l, V01/V02, k_q = plant value * (1 + x).
        """
        mm = mismatch
        f_m, f_b, f_beta, f_cl, f_v0, f_kq = (
            (1.0 + mm.m, 1.0 + mm.b, 1.0 + mm.beta_e, 1.0 + mm.cl, 1.0 + mm.v0, 1.0 + mm.kq)
            if mm is not None else (1.0,) * 6)
        return cls(
            m=plant.m_kg * f_m, a1=plant.a1_m2, a2=plant.a2_m2, b=plant.b_nspm * f_b,
            beta=plant.beta_e_pa * f_beta, v01=plant.v01_m3 * f_v0, v02=plant.v02_m3 * f_v0,
            cl=plant.cl_m3ps_pa * f_cl,
            g=plant.kq * f_kq * plant.ki_apv, ps=plant.ps_pa, pr=plant.pr_pa, u_max=plant.u_max_v,
            a_f=design.a_f_n, sf_tanh=design.sf_shape == 'tanh', sf_slope=design.sf_slope_spm,
            k1=design.k1, k2s1=design.k2s1,
            k2=design.k2s1 + design.delta_d_n ** 2 / (4.0 * design.eps2),
            k3s1=design.k3s1, k3=design.k3s1 + design.delta_q ** 2 / (4.0 * design.eps3),
            theta_min=design.theta_min, theta_max=design.theta_max, gamma=design.gamma,
            model_acceleration=design.acceleration == 'model',
            adaptive=design.controller == 'ftc',
            adapt_isolated=design.adapt_on == 'internal_leak',
            freeze_saturated=design.adapt_when_saturated is False)

    def friction_shape(self, v: float) -> Tuple[float, float]:
        """(S_f(v), dS_f/dv) (:func:`friction_shape`)."""
        return friction_shape(self, v)


def friction_shape(dm: DesignModel, v: float) -> Tuple[float, float]:
    """(S_f(v), dS_f/dv) of the design model's Coulomb term: atan(c v) (Table 2) or tanh(c v)."""
    cv = dm.sf_slope * v
    if dm.sf_tanh:
        th = math.tanh(cv)
        return th, dm.sf_slope * (1.0 - th * th)
    return math.atan(cv), dm.sf_slope / (1.0 + cv * cv)


def backstepping_errors(dm: DesignModel, ref: Reference, y: float, v: float, p1: float,
                        p2: float) -> Tuple[float, float, float, float, float, float]:
    """z1, z2, z3 and the intermediate terms of Steps 1-2 (24)-(26), (32).

    ``ref`` is ``(x1d, x1d', x1d'', x1d''')``. Returns
    ``(z1, z2, z3, x2eq_dot, sf, dsf)`` where z3 = xbar3 - alpha2 with xbar3 = A1 P1 - A2 P2.
    """
    xd, xd1, xd2, _ = ref
    z1 = y - xd
    z2 = v - (xd1 - dm.k1 * z1)                      # (24)
    x2eq_dot = xd2 - dm.k1 * (v - xd1)
    sf, dsf = friction_shape(dm, v)
    alpha2 = dm.b * v + dm.a_f * sf + dm.m * x2eq_dot - dm.k2 * z2   # (26), (29)
    z3 = dm.a1 * p1 - dm.a2 * p2 - alpha2
    return z1, z2, z3, x2eq_dot, sf, dsf


def model_terms(dm: DesignModel, y: float, v: float, p1: float,
                p2: float) -> Tuple[float, float, float]:
    """(f2, f3, sqrt|P_L|) of eq (18) at the current position and pressures."""
    v1 = dm.v01 + dm.a1 * y
    v2 = dm.v02 - dm.a2 * y
    pl = p1 - p2
    c1 = dm.a1 / v1 * dm.beta
    c2 = dm.a2 / v2 * dm.beta
    f2 = c1 * (dm.a1 * v + dm.cl * pl) + c2 * (dm.a2 * v + dm.cl * pl)
    sq = math.sqrt(abs(pl))
    return f2, (c1 + c2) * (sq if pl >= 0.0 else -sq), sq


def input_gain(dm: DesignModel, y: float, p1: float, p2: float, u_nonneg: bool) -> float:
    """f1(x) = (A1 R1 / V1 + A2 R2 / V2) beta_e g of eq (18), R1, R2 of (15) for s(u)."""
    if u_nonneg:
        r1 = math.sqrt(max(dm.ps - p1, 0.0))
        r2 = math.sqrt(max(p2 - dm.pr, 0.0))
    else:
        r1 = math.sqrt(max(p1 - dm.pr, 0.0))
        r2 = math.sqrt(max(dm.ps - p2, 0.0))
    return (dm.a1 * r1 / (dm.v01 + dm.a1 * y) + dm.a2 * r2 / (dm.v02 - dm.a2 * y)) * dm.beta * dm.g


def lyapunov_v3(dm: DesignModel, z2: float, z3: float) -> float:
    """V3 = m z2^2 / 2 + z3^2 / 2, eq (39)."""
    return 0.5 * dm.m * z2 * z2 + 0.5 * z3 * z3


class ControlOutput(NamedTuple):
    """One sample of the control law (34) with (47)."""

    u_v: float           # saturated command, what is sent to the valve
    u_unsat_v: float     # (34) before saturation
    z1_m: float
    z2_mps: float
    z3_n: float
    theta_hat: float     # estimate used for this sample
    ftc_active: bool     # adaptation ran at this sample (I_m of the previous sample = 1)
    leak_lpm_est: float  # theta_hat sqrt|P_L| in L/min: the fault flow the FTC compensates


class ControllerMemory(NamedTuple):
    """What the controller carries from one sample to the next."""

    theta_hat: float     # estimate of C_t (47) for the next sample
    non_finite: int = 0  # samples whose law gave a non-finite u or theta_hat (0 V commanded)


class MeasuredState(NamedTuple):
    """The measured quantities the law reads (any record with these fields will do, e.g. the
    state record :data:`hydro_ftc.core.topics.STATE_RECORD`)."""

    y_m: float
    v_mps: float
    a_mps2: float
    p1_pa: float
    p2_pa: float


class MeasuredFields(Protocol):
    """What :func:`control_law` and :func:`~hydro_ftc.core.detector.detector_update` read of a
    measured state: a :class:`MeasuredState`, a state record, any record with these fields."""

    @property
    def y_m(self) -> float: ...
    @property
    def v_mps(self) -> float: ...
    @property
    def a_mps2(self) -> float: ...
    @property
    def p1_pa(self) -> float: ...
    @property
    def p2_pa(self) -> float: ...


def control_law(dm: DesignModel, ref: Reference, state: MeasuredFields,
                memory: ControllerMemory, flag_prev: bool,
                period_s: float) -> Tuple[ControlOutput, ControllerMemory]:
    """One sample of (34)-(36) with (47): u from the measured ``state`` (fields ``y_m``,
    ``v_mps``, ``a_mps2``, ``p1_pa``, ``p2_pa``) and the reference ``ref`` (x_1d and its
    derivatives at t_k), theta_hat advanced by one explicit Euler step of the projected
    adaptation law (22) while I_m(k-1) = 1.

    Returns ``(ControlOutput, ControllerMemory)`` (the memory for sample k+1).
    """
    y, v, a, p1, p2 = state.y_m, state.v_mps, state.a_mps2, state.p1_pa, state.p2_pa
    theta_hat = memory.theta_hat
    z1, z2, z3, x2eq_dot, sf, dsf = backstepping_errors(dm, ref, y, v, p1, p2)
    xd1, xd2, xd3 = ref[1], ref[2], ref[3]
    if dm.model_acceleration:
        a = (dm.a1 * p1 - dm.a2 * p2 - dm.b * v - dm.a_f * sf) / dm.m
    # alpha2_dot (33): alpha2 = B x2 + A_f S_f(x2) + m x2eq_dot - k2 z2.
    k1, k2, m = dm.k1, dm.k2, dm.m
    da_dt = m * (xd3 + k1 * xd2) + k2 * (xd2 + k1 * xd1)
    da_dx1 = -k2 * k1
    da_dx2 = dm.b + dm.a_f * dsf - m * k1 - k2
    alpha2_dot = da_dt + da_dx1 * v + da_dx2 * a
    f2, f3, sq = model_terms(dm, y, v, p1, p2)
    # f1 u = f2 + alpha2_dot + theta_hat f3 - z2 - (k3s1 + k3s2) z3  (34), (35)
    numer = f2 + alpha2_dot + theta_hat * f3 - z2 - dm.k3 * z3
    f1 = input_gain(dm, y, p1, p2, numer >= 0.0)   # s(u) = s(numer) since f1 > 0 (21)
    u_unsat = numer / f1 if f1 > 1e-9 else math.copysign(dm.u_max, numer)
    u = max(-dm.u_max, min(dm.u_max, u_unsat))
    active = dm.adaptive and bool(flag_prev)
    if active and dm.freeze_saturated and u != u_unsat:
        active = False  # anti-windup: z3 under saturation says nothing about theta
    theta_next = theta_hat
    if active:
        tau = -f3 * z3                    # tau = phi z3, phi = -f3 (Theorem 8)
        rate = projection(theta_hat, dm.gamma * tau, dm.theta_min, dm.theta_max)
        theta_next = min(dm.theta_max, max(dm.theta_min, theta_hat + period_s * rate))
    return (ControlOutput(u, u_unsat, z1, z2, z3, theta_hat, active, theta_hat * sq * M3PS_TO_LPM),
            ControllerMemory(theta_next, memory.non_finite))
