"""Independent oracles for the detector's own equations (issue 33): V3 (39), Vr (42), the
persistence/latch rule on (45), r (46), and the trace metrics of z1, u, the leak flow. The
oracles (numpy, from the equations as the project states them, without the project's
DesignModel, backstepping_errors, lyapunov_v3, threshold_vr, detector_update or
MetricsAccumulator) are in test/detector_oracle.py."""
import math

import numpy as np
import pytest

from hydro_ftc.core.controller import DesignModel, MeasuredState
from hydro_ftc.core.detector import detector_config, detector_update, initial_detector_state
from hydro_ftc.core.metrics import compute_metrics
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import scenario_info
from hydro_ftc.core.trajectory import paper_trajectory

from conftest import compiled_core, reference_core
from detector_oracle import oracle_flag, oracle_v3, oracle_vr

T = 1e-3


@pytest.fixture(scope='module', params=[reference_core, compiled_core],
                ids=['reference', 'compiled'])
def faulty(scenarios_dir, request):
    """Case 1 (NRC: the loop does not react to I_m), fault at 1.5 s, 7 s, by each core."""
    scen = load_scenario(scenarios_dir / 'case1.yaml',
                         {'sim.duration_s': 7.0, 'fault.t_f_s': 1.5, 'design.controller': 'nrc'})
    trace, metrics = request.param(scen)
    return scen, trace, metrics


def test_v3_is_m_z2_squared_over_2_plus_z3_squared_over_2(faulty):
    scen, trace, _ = faulty
    assert scen.mismatch.m == scen.mismatch.b == 0.0    # the design model is the plant's
    z1, z2, z3, v3 = oracle_v3(scen, trace)
    np.testing.assert_allclose(trace['z1_m'], z1, rtol=0, atol=1e-15)
    np.testing.assert_allclose(trace['z2_mps'], z2, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(trace['z3_n'], z3, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(trace['v3'], v3, rtol=1e-9, atol=1e-9)
    # the state is a real one: V3 spans orders of magnitude, z3 dominates after the fault
    assert v3.max() > 1e3 * v3[trace['t_s'] > 0.5].min()


def test_v3_of_one_hand_computed_state(scenarios_dir):
    """(39) at one state off the reference, numbers worked out in the test."""
    scen = load_scenario(scenarios_dir / 'case1.yaml')
    p, d = scen.plant, scen.design
    t, y, v, p1, p2 = 2.1, 0.05, 0.3, 4.0e6, 3.0e6
    xd, xd1, xd2, _ = paper_trajectory(t)
    k2 = d.k2s1 + d.delta_d_n ** 2 / (4.0 * d.eps2)
    z2 = v - xd1 + d.k1 * (y - xd)
    z3 = p.a1_m2 * p1 - p.a2_m2 * p2 - (p.b_nspm * v + d.a_f_n * math.atan(d.sf_slope_spm * v)
                                        + p.m_kg * (xd2 - d.k1 * (v - xd1)) - k2 * z2)
    dm = DesignModel.for_scenario(scen)
    out, _ = detector_update(dm, detector_config(dm, scen.design, scen.detector, T),
                             initial_detector_state(), paper_trajectory(t), t,
                             MeasuredState(y, v, 0.0, p1, p2), False)
    assert out.v3 == pytest.approx(p.m_kg * z2 * z2 / 2 + z3 * z3 / 2, rel=1e-12)
    # the first sample seen gives V3(0) of the bound (42), which starts at t0 = 0
    assert out.vr == pytest.approx(oracle_vr(scen, t, out.v3), rel=1e-12)
    assert out.raw_violation and not out.i_m    # V3 > Vr, but one sample < persistence


def test_vr_is_eq_42_from_the_first_sample(faulty):
    scen, trace, _ = faulty
    assert not trace['no_decision'].any()      # one bound from t0 = 0: no restart
    t = trace['t_s'] - trace['t_s'][0]
    np.testing.assert_allclose(trace['vr'], oracle_vr(scen, t, trace['v3'][0]), rtol=1e-12)
    assert oracle_vr(scen, t, 0.0)[-1] == pytest.approx((1e5 + 1e5) / 100.0, rel=1e-6)


def test_flag_and_residual_follow_the_persistence_rule_on_the_trace(faulty):
    scen, trace, _ = faulty
    _, _, _, v3 = oracle_v3(scen, trace)
    vr = oracle_vr(scen, trace['t_s'] - trace['t_s'][0], v3[0])
    raw = v3 > vr
    # no sample is so close to the bound that rounding decides it (sample 0: V3 = Vr = V3(0))
    assert v3[0] == vr[0] and np.min(np.abs(v3 - vr)[1:] / vr[1:]) > 1e-9
    np.testing.assert_array_equal(trace['raw_violation'] > 0.5, raw)
    want = oracle_flag(raw, scen.detector.persistence_s, T, scen.detector.latch)
    assert scen.detector.latch and want.any() and not want.all()
    np.testing.assert_array_equal(trace['i_m'] > 0.5, want)
    np.testing.assert_array_equal(trace['residual'], np.where(want, trace['v3'], 0.0))


class _Scripted:
    """The detector's step over a scripted sequence of samples: 'v' a violating one, '.' a calm one.

    Reference x1d = 0 at rest (a constant trajectory), so z1 = 0 and alpha2 = 0 at y = v = 0:
    a calm sample has v = 0 and A1 P1 = A2 P2 (V3 = 0, up to rounding), a violating one
    v = 1 m/s (z2 = 1 m/s, z3 = -alpha2 ~ 2.3 kN: V3 ~ 2.6e6, far above Vr ~ eps t, 200 a
    millisecond; the test checks that the raw violations are the script's)."""

    def __init__(self, scen, persistence_s, latch):
        self.scen = with_overrides(scen, {'detector.persistence_s': persistence_s,
                                          'detector.latch': latch})
        self.dm = DesignModel.for_scenario(self.scen)
        self.cfg = detector_config(self.dm, self.scen.design, self.scen.detector, T)
        self.transitions = []   # (t_s, new I_m)
        p = self.scen.plant
        self.p2 = 3.0e6
        self.p1 = self.p2 * p.a2_m2 / p.a1_m2

    def run(self, script):
        outs, memory = [], initial_detector_state()
        for k, c in enumerate(script):
            out, memory = detector_update(self.dm, self.cfg, memory, (0.0, 0.0, 0.0, 0.0), k * T,
                                          MeasuredState(0.0, 1.0 if c == 'v' else 0.0, 0.0,
                                                        self.p1, self.p2), False)
            if out.i_m != (outs[-1].i_m if outs else False):
                self.transitions.append((k * T, out.i_m))
            outs.append(out)
        return outs


@pytest.mark.parametrize('persistence_s, need', [(0.0, 1), (0.001, 1), (0.003, 3),
                                                 (0.0025, 3), (0.005, 5), (0.0101, 11)])
@pytest.mark.parametrize('latch', [True, False])
def test_flag_rises_at_exactly_the_ceil_p_over_t_th_violating_sample(scenarios_dir,
                                                                     persistence_s, need, latch):
    scen = load_scenario(scenarios_dir / 'case1.yaml')
    assert need == max(1, math.ceil(round(persistence_s / T, 9)))
    d = _Scripted(scen, persistence_s, latch)
    # one calm start, a run of need-1 violations broken by a calm sample, then need of them,
    # then calm samples again
    script = '.' + 'v' * (need - 1) + '.' + 'v' * need + '...'
    outs = d.run(script)
    raw = [o.raw_violation for o in outs]
    assert raw == [c == 'v' for c in script]            # the script does what it says
    flags = [o.i_m for o in outs]
    rise = 1 + (need - 1) + 1 + need - 1               # the need-th of the second run
    assert flags[:rise] == [False] * rise               # not one sample earlier
    assert flags[rise] is True
    assert flags[rise + 1:] == ([True] * 3 if latch else [False] * 3)
    assert [o.residual for o in outs] == [o.v3 if f else 0.0 for o, f in zip(outs, flags)]
    assert d.transitions == ([(rise * T, True)] if latch else
                                 [(rise * T, True), ((rise + 1) * T, False)])


@pytest.mark.parametrize('latch', [True, False])
def test_a_broken_run_starts_the_count_again(scenarios_dir, latch):
    """Violation runs of 4 samples separated by one calm sample never reach a persistence
    of 5 samples, however many runs there are."""
    d = _Scripted(load_scenario(scenarios_dir / 'case1.yaml'), 0.005, latch)
    outs = d.run('.' + 'vvvv.' * 20)
    assert sum(o.raw_violation for o in outs) == 80
    assert not any(o.i_m for o in outs)


def test_trace_metrics_equal_a_numpy_computation_on_the_trace(faulty):
    """rms_z1_m_1_to_tf, max_abs_z1_m_1_to_tf (z1 over [1 s, T_f)), rms_z1_m_last5,
    max_abs_z1_m_last5 (z1 over the last 5 s: [2 s, 7 s)), max_abs_u_v,
    max_leak_flow_lpm (max |q_leak|) from numpy masks of the trace."""
    scen, trace, metrics = faulty
    t, z1 = trace['t_s'], trace['z1_m']
    t_end = len(t) * T
    a = z1[(t >= 1.0) & (t < 1.5)]
    b = z1[(t >= t_end - 5.0) & (t < t_end)]
    assert len(a) == 500 and len(b) == 5000
    want = {'rms_z1_m_1_to_tf': np.sqrt(np.mean(a ** 2)),
            'max_abs_z1_m_1_to_tf': np.max(np.abs(a)),
            'rms_z1_m_last5': np.sqrt(np.mean(b ** 2)),
            'max_abs_z1_m_last5': np.max(np.abs(b)),
            'max_abs_u_v': np.max(np.abs(trace['u_v'])),
            'max_leak_flow_lpm': np.max(np.abs(trace['q_leak_lpm']))}
    for m in (metrics, compute_metrics(trace, scenario_info(scen))):
        for key, value in want.items():
            assert m[key] == pytest.approx(value, rel=1e-12), key
    # the windows differ: a metric read from the wrong one would not pass
    assert want['rms_z1_m_1_to_tf'] != pytest.approx(want['rms_z1_m_last5'], rel=1e-3)
    assert want['max_leak_flow_lpm'] > 30.0         # the fault's ~38 L/min at ~2 MPa
