"""Off-line identification of the actuator's parameters from a fault-free recording (issue 31).

The paper assumes every parameter other than C_t "can be identified off-line" (Section 2,
Remark 7; Table 1). This module does it by linear least squares on the model of Section 2,
which is linear in the unknowns once the derivatives are taken through a filter. No ROS import.

Motion, eq. (1) with the friction (2)-(3) as viscous plus Coulomb and a constant load F_L
(the part of F_e that does not change):

    m y'' + B y' + f_c sgn(y') + F_L = A1 P1 - A2 P2                            (1), (2)

unknowns theta_m = (m, B, f_c, F_L); sgn(v) of the measured velocity is smoothed as
tanh(v / :data:`COULOMB_VELOCITY_MPS`) (as the plant's (3)). These are the physical levels,
whatever shape the design model's S_f of (13) has: the design's amplitude is A_f = f_c /
S_f(inf) (:func:`parameter_values`: atan saturates at pi/2, tanh at 1), so that A_f S_f(v)
tends to the identified f_c. The Stribeck hump f_s - f_c of (3) is not identified (it is
lumped into the bounded disturbance of (20b), as the paper lumps F_s - A_f S_f).

Pressures, eqs (4), (5), (6):

    A1 y' = -(1/beta_e) V1 P1' - C_l (P1 - P2) + k_q x_v R1                     (4), (6)
    A2 y' = +(1/beta_e) V2 P2' - C_l (P1 - P2) + k_q x_v R2

with V1 = V01 + A1 y, V2 = V02 - A2 y, R1, R2 of (15) and the spool x_v = k_i u through the
servovalve's own dynamics (10) or (9) (:func:`spool`: omega_v, zeta_v or tau_v of the data
sheet; a static valve x_v = k_i u as the design model (14) has it biased beta_e by -9.5 % on
the project's plant, the 100 Hz valve's lag read as compressibility); unknowns theta_p =
(1/beta_e, C_l, k_q), both chambers stacked in one fit. The geometry (A1, A2, V01, V02), P_s,
P_r, k_i and the valve dynamics are taken as known (data sheet; the base parameter file).

Filtered derivatives. Every term of an equation goes through the same zero-phase low-pass
H(f) = (1 + (f/f_c)^2)^-2 (:func:`filtered`, by FFT over the even extension of the record;
:data:`EDGE_S` at both ends is dropped), and derivatives are (2 pi j f)^n H(f): a linear
filter commutes with the linear equations, so the fit is between filtered quantities and the
noise above f_c is gone. Products with slowly varying factors (V1 P1') are formed after
filtering. The filtered data are band-limited to f_c and are decimated to 4 f_c before the
fit (the information is kept, the rows are fewer).

Intervals. theta_hat = argmin ||X theta - b||^2 on columns scaled to unit RMS; its
covariance is the Newey-West (Bartlett) estimate (X'X)^-1 S (X'X)^-1 - the residuals of
filtered data are correlated - and each parameter's 95 % interval is +- 1.96 sigma. It is the
interval of the noise only: the model's structural errors (the Stribeck hump that S_f does
not have, the servovalve's lag that the static valve neglects) bias the estimates and are not
in it (docs/identification.md states what they cost on the project's own plant).

Persistence of excitation: a parameter whose interval is wider than
:data:`MAX_REL_HALF_WIDTH` of its estimate, whose regressor is nearly a combination of the
others (variance inflation above :data:`MAX_VIF`) or whose estimate has the wrong sign gets
a warning: the recording does not excite it enough (record
``config/scenarios/excitation.yaml``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

DEFAULT_CUTOFF_HZ = 15.0
"""f_c of the filter H (Hz): well below the servovalve (100 Hz) and the sample rate."""
EDGE_S = 0.3
"""Seconds dropped at both ends of a record (the filter's edge transient)."""
MAX_REL_HALF_WIDTH = 0.1
MAX_VIF = 100.0
Z95 = 1.959963984540054
MIN_SAMPLES = 2000

COULOMB_VELOCITY_MPS = 1.0e-3
"""sgn(v) of the Coulomb regressor smoothed as tanh(v / this) (m/s)."""
MOTION = ('m_kg', 'b_nspm', 'fc_n', 'f_load_n')
PRESSURE = ('inv_beta', 'cl_m3ps_pa', 'kq')
NAMES = {'m_kg': 'mass m (kg)', 'b_nspm': 'viscous friction B (N s/m)',
         'fc_n': 'Coulomb friction f_c (N)', 'f_load_n': 'constant load F_L (N)',
         'beta_e_pa': 'bulk modulus beta_e (Pa)', 'cl_m3ps_pa': 'leakage C_l (m^3/(s Pa))',
         'kq': 'valve flow gain k_q (m^3/(s A sqrt(Pa)))'}


class IdentificationError(ValueError):
    """The recording cannot be identified from (too short, not finite, no motion)."""


@dataclass(frozen=True)
class Known:
    """What identification takes as known: geometry, supply, valve gain k_i, S_f's shape."""

    a1_m2: float
    a2_m2: float
    v01_m3: float
    v02_m3: float
    ps_pa: float
    pr_pa: float
    ki_apv: float
    sf_tanh: bool
    sf_slope_spm: float
    valve_model: str = 'static'
    omega_v_radps: float = 628.0
    zeta_v: float = 0.7
    tau_v_s: float = 1.6e-3

    @classmethod
    def of_scenario(cls, scenario: Any) -> 'Known':
        p, d = scenario.plant, scenario.design
        return cls(p.a1_m2, p.a2_m2, p.v01_m3, p.v02_m3, p.ps_pa, p.pr_pa, p.ki_apv,
                   d.sf_shape == 'tanh', d.sf_slope_spm, p.valve_model, p.omega_v_radps,
                   p.zeta_v, p.tau_v_s)


@dataclass
class Estimate:
    """One parameter: value, 95 % interval, the variance inflation of its regressor."""

    name: str
    value: float
    low: float
    high: float
    vif: float
    warning: Optional[str] = None

    @property
    def rel_half_width(self) -> float:
        return (self.high - self.low) / 2.0 / abs(self.value) if self.value else math.inf


@dataclass
class Identification:
    """The result: estimates, residual statistics, warnings and the fitted signals."""

    estimates: Dict[str, Estimate]
    residuals: Dict[str, Dict[str, float]]
    warnings: List[str]
    samples: int
    duration_s: float
    cutoff_hz: float
    signals: Dict[str, np.ndarray] = field(default_factory=dict)

    def value(self, name: str) -> float:
        return self.estimates[name].value


def filtered(x: np.ndarray, period_s: float, cutoff_hz: float, order: int = 0) -> np.ndarray:
    """The zero-phase low-pass H(f) = (1 + (f/f_c)^2)^-2 of ``x`` (uniform samples), times
    (2 pi j f)^order: the filtered ``order``-th derivative. By FFT over the even extension
    (x reversed, x, x reversed), so the record's ends do not wrap; their edge transient is
    the caller's to drop (:data:`EDGE_S`)."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    if n == 0:
        return x
    ext = np.concatenate([x[::-1], x, x[::-1]])
    f = np.fft.rfftfreq(3 * n, period_s)
    h = (1.0 + (f / cutoff_hz) ** 2) ** -2 * (2j * np.pi * f) ** order
    return np.fft.irfft(np.fft.rfft(ext) * h, 3 * n)[n:2 * n]


def coulomb_regressor(v: np.ndarray) -> np.ndarray:
    """sgn(v) smoothed as tanh(v / :data:`COULOMB_VELOCITY_MPS`)."""
    return np.tanh(np.asarray(v, dtype=float) / COULOMB_VELOCITY_MPS)


def spool(u: np.ndarray, period_s: float, known: Known) -> np.ndarray:
    """x_v of the command: k_i u through the servovalve of the data sheet - second order (10),
    first order (9) or static (x_v = k_i u) - by FFT over the even extension (edges dropped by
    the caller)."""
    xv = known.ki_apv * np.asarray(u, dtype=float)
    if known.valve_model == 'static' or not len(xv):
        return xv
    n = len(xv)
    ext = np.concatenate([xv[::-1], xv, xv[::-1]])
    s = 2j * np.pi * np.fft.rfftfreq(3 * n, period_s)
    if known.valve_model == 'second_order':
        w, z = known.omega_v_radps, known.zeta_v
        h = w * w / (s * s + 2.0 * z * w * s + w * w)
    else:
        h = 1.0 / (known.tau_v_s * s + 1.0)
    # u of sample k was held over [t_k - T, t_k): on average half a period before t_k
    h = h * np.exp(s * period_s / 2.0)
    return np.fft.irfft(np.fft.rfft(ext) * h, 3 * n)[n:2 * n]


def valve_roots(u: np.ndarray, p1: np.ndarray, p2: np.ndarray, known: Known
                ) -> Tuple[np.ndarray, np.ndarray]:
    """R1, R2 of (15) (the square roots clipped at 0)."""
    pos = u >= 0.0
    ps, pr = known.ps_pa, known.pr_pa
    r1 = np.where(pos, np.sqrt(np.clip(ps - p1, 0, None)), np.sqrt(np.clip(p1 - pr, 0, None)))
    r2 = np.where(pos, np.sqrt(np.clip(p2 - pr, 0, None)), np.sqrt(np.clip(ps - p2, 0, None)))
    return r1, r2


def _newey_west(x: np.ndarray, e: np.ndarray, lags: int) -> np.ndarray:
    """Covariance of the LS estimate with Bartlett-weighted residual autocovariances."""
    bread = np.linalg.pinv(x.T @ x)
    g = x * e[:, None]
    s = g.T @ g
    for lag in range(1, lags + 1):
        w = 1.0 - lag / (lags + 1.0)
        gam = g[lag:].T @ g[:-lag]
        s += w * (gam + gam.T)
    return bread @ s @ bread


def least_squares(x: np.ndarray, b: np.ndarray, lags: int
                  ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(theta, covariance, residual, VIF per column) of min ||x theta - b|| (columns scaled
    to unit RMS for the solve)."""
    scale = np.sqrt(np.mean(x ** 2, axis=0))
    scale[scale == 0] = 1.0
    xs = x / scale
    theta_s, *_ = np.linalg.lstsq(xs, b, rcond=None)
    e = b - xs @ theta_s
    cov_s = _newey_west(xs, e, lags)
    theta = theta_s / scale
    cov = cov_s / np.outer(scale, scale)
    with np.errstate(all='ignore'):   # the constant column has no correlation (NaN)
        c = np.corrcoef(xs, rowvar=False) if xs.shape[1] > 1 else np.ones((1, 1))
        vif = np.diag(np.linalg.pinv(np.nan_to_num(c, nan=0.0)))
    const = np.std(xs, axis=0) < 1e-12
    vif = np.where(const, 1.0, vif)   # the constant column: no correlation to speak of
    return theta, cov, e, vif


def _uniform(trace: Mapping[str, np.ndarray], names: Sequence[str]
             ) -> Tuple[Dict[str, np.ndarray], np.ndarray, int]:
    """The trace's columns on the full sample grid (gaps interpolated) and a mask of the
    samples at least :data:`EDGE_S`-like far from a gap; (columns, keep, gaps)."""
    k = np.asarray(trace['sample'], dtype=float)
    order = np.argsort(k)
    k = k[order]
    full = np.arange(k[0], k[-1] + 1.0)
    cols = {n: np.interp(full, k, np.asarray(trace[n], dtype=float)[order]) for n in names}
    real = np.zeros(len(full), dtype=bool)
    real[(k - k[0]).astype(int)] = True
    return cols, real, int(np.count_nonzero(np.diff(k) > 1))


def identify(trace: Mapping[str, np.ndarray], known: Known, period_s: float,
             cutoff_hz: float = DEFAULT_CUTOFF_HZ) -> Identification:
    """Least-squares estimates of m, B, A_f, F_L, beta_e, C_l, k_q from a fault-free trace
    (fields ``sample``, ``y_m``, ``v_mps``, ``p1_pa``, ``p2_pa``, ``u_v``: the valve command
    held over the period before each sample) - see the module docstring."""
    names = ('y_m', 'v_mps', 'p1_pa', 'p2_pa', 'u_v')
    for name in names + ('sample',):
        if name not in trace:
            raise IdentificationError(f'the recording has no {name}')
    if len(trace['sample']) < MIN_SAMPLES:
        raise IdentificationError(f'{len(trace["sample"])} samples: identification needs at '
                                  f'least {MIN_SAMPLES} ({MIN_SAMPLES * period_s:g} s)')
    cols, real, gaps = _uniform(trace, names)
    for name, c in cols.items():
        if not np.all(np.isfinite(c)):
            raise IdentificationError(f'{name} has non-finite values')
    T = period_s
    y, v, p1, p2, u = (cols[n] for n in names)
    fc = cutoff_hz

    def flt(x: np.ndarray, order: int = 0) -> np.ndarray:
        return filtered(x, T, fc, order)

    n = len(y)
    edge = int(round(max(EDGE_S, 5.0 / fc) / T))
    if n <= 2 * edge + MIN_SAMPLES // 2:
        raise IdentificationError(f'{n * T:g} s: too short for the filter edges '
                                  f'({2 * edge * T:g} s)')
    # samples far from a gap and from the ends
    near_gap = np.convolve(~real, np.ones(2 * edge + 1), mode='same') > 0
    keep = ~near_gap
    keep[:edge] = False
    keep[n - edge:] = False
    q = max(1, int(1.0 / (4.0 * fc * T)))
    idx = np.flatnonzero(keep)[::q]
    if len(idx) < 50:
        raise IdentificationError('too few samples left after the filter edges and gaps')
    lags = 8
    yd1, yd2 = flt(y, 1), flt(y, 2)
    a1, a2 = known.a1_m2, known.a2_m2
    force = flt(a1 * p1 - a2 * p2)
    sf = flt(coulomb_regressor(v))
    xm = np.column_stack([yd2, yd1, sf, np.ones(n)])[idx]
    th_m, cov_m, e_m, vif_m = least_squares(xm, force[idx], lags)
    # pressures: both chambers stacked
    xv = spool(u, T, known)
    r1, r2 = valve_roots(xv, p1, p2, known)
    pl = flt(p1 - p2)
    v1 = known.v01_m3 + a1 * y
    v2 = known.v02_m3 - a2 * y
    x1 = np.column_stack([-v1 * flt(p1, 1), -pl, flt(xv * r1)])[idx]
    x2 = np.column_stack([v2 * flt(p2, 1), -pl, flt(xv * r2)])[idx]
    b1, b2 = (a1 * yd1)[idx], (a2 * yd1)[idx]
    xp = np.vstack([x1, x2])
    bp = np.concatenate([b1, b2])
    th_p, cov_p, e_p, vif_p = least_squares(xp, bp, lags)
    # the NW sum over a stacked record mixes the two chambers at the seam only (1 row)
    est: Dict[str, Estimate] = {}
    for i, name in enumerate(MOTION):
        sd = math.sqrt(max(cov_m[i, i], 0.0))
        est[name] = Estimate(name, float(th_m[i]), float(th_m[i] - Z95 * sd),
                             float(th_m[i] + Z95 * sd), float(vif_m[i]))
    for i, name in enumerate(PRESSURE):
        sd = math.sqrt(max(cov_p[i, i], 0.0))
        est[name] = Estimate(name, float(th_p[i]), float(th_p[i] - Z95 * sd),
                             float(th_p[i] + Z95 * sd), float(vif_p[i]))
    inv = est.pop('inv_beta')
    beta = Estimate('beta_e_pa', 1.0 / inv.value if inv.value > 0 else math.inf,
                    1.0 / inv.high if inv.high > 0 else math.inf,
                    1.0 / inv.low if inv.low > 0 else math.inf, inv.vif)
    est = {'m_kg': est['m_kg'], 'b_nspm': est['b_nspm'], 'fc_n': est['fc_n'],
           'f_load_n': est['f_load_n'], 'beta_e_pa': beta, 'cl_m3ps_pa': est['cl_m3ps_pa'],
           'kq': est['kq']}
    warnings = excitation_warnings(est)
    if gaps:
        warnings.append(f'{gaps} gap(s) in the samples: interpolated, and the samples within '
                        f'{edge * T:g} s of each left out of the fit')

    def stats(e: np.ndarray, b: np.ndarray, unit: str) -> Dict[str, Any]:
        return {'rms': float(np.sqrt(np.mean(e ** 2))),
                'r2': float(1.0 - np.sum(e ** 2) / max(np.sum((b - b.mean()) ** 2), 1e-300)),
                'unit': unit}
    residuals = {'motion': stats(e_m, force[idx], 'N'),
                 'pressure': stats(e_p * 1.0, bp, 'm^3/s')}
    t = np.arange(n) * T
    signals = {'t_s': t[idx], 'force_n': force[idx], 'force_model_n': xm @ th_m,
               'flow1_m3ps': b1, 'flow1_model_m3ps': x1 @ th_p,
               'flow2_m3ps': b2, 'flow2_model_m3ps': x2 @ th_p}
    return Identification(est, residuals, warnings, int(len(idx)), float(n * T), fc, signals)


def excitation_warnings(est: Mapping[str, Estimate]) -> List[str]:
    """The persistence-of-excitation warnings (module docstring); also set on each
    estimate's ``warning``."""
    out = []
    for name, e in est.items():
        why = []
        positive = name != 'f_load_n'
        if positive and not e.value > 0:
            why.append(f'its estimate {e.value:.3g} is not positive')
        elif name != 'f_load_n' and e.rel_half_width > MAX_REL_HALF_WIDTH:
            why.append(f'its 95 % interval is +-{100 * e.rel_half_width:.0f} % of the '
                       f'estimate (more than {100 * MAX_REL_HALF_WIDTH:.0f} %)')
        if e.vif > MAX_VIF:
            why.append(f'its regressor is nearly a combination of the others (variance '
                       f'inflation {e.vif:.3g} > {MAX_VIF:g})')
        if why:
            e.warning = '; '.join(why)
            out.append(f'{NAMES[name]}: {e.warning}: the recording does not excite it enough '
                       f'(record config/scenarios/excitation.yaml, or longer)')
    return out


def sf_limit(known: Known) -> float:
    """S_f(v -> inf) of the design model's shape (13): pi/2 for atan, 1 for tanh."""
    return 1.0 if known.sf_tanh else math.pi / 2.0


def parameter_values(ident: Identification, known: Known) -> Dict[str, float]:
    """The ``ros__parameters`` values of the identified model (dotted keys). The plant's
    Coulomb and stiction levels f_c = f_s are the estimate (no Stribeck hump identified), the
    design's A_f = f_c / S_f(inf) (module docstring)."""
    e = ident.estimates
    fc = max(e['fc_n'].value, 0.0)
    return {'plant.m_kg': e['m_kg'].value, 'plant.b_nspm': max(e['b_nspm'].value, 0.0),
            'plant.fc_n': fc, 'plant.fs_n': fc, 'plant.fe_n': e['f_load_n'].value,
            'plant.beta_e_pa': e['beta_e_pa'].value,
            'plant.cl_m3ps_pa': max(e['cl_m3ps_pa'].value, 0.0), 'plant.kq': e['kq'].value,
            'design.a_f_n': fc / sf_limit(known)}
