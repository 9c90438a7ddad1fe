"""The fault classes of issue 17 in the plant (hydro_ftc/core/plant.py): each enters exactly the
equation it names, with the onset profile (12), off at its default, range-checked, live-settable
with the onset rule, and recorded in the truth record."""
import math
from dataclasses import replace

import pytest

from hydro_ftc.core.engine import FAULT_CLASS_FIELDS, PlantStage
from hydro_ftc.core.params import FaultParams, ParameterError, load_scenario
from hydro_ftc.core.plant import (derivative, external_leak_flows_m3ps, fault_active,
                                  fault_profile, friction_n, pressure_bias_pa, valve_flows_m3ps)

KEYS = ('fault.ext_leak_a_ct', 'fault.ext_leak_b_ct', 'fault.supply_drop_pa',
        'fault.p1_bias_pa', 'fault.p2_bias_pa', 'fault.friction_scale',
        'fault.valve_gain_scale')
X = (0.01, 0.2, 4.0e6, 2.5e6, 0.004, 0.0)   # y, v, P1, P2, x_v (A), xvdot


@pytest.fixture(scope='module')
def plant():
    s = load_scenario(None, {'plant.valve_model': 'second_order'})
    return s.plant


def healthy():
    return FaultParams(ct=0.0, mu=10.0, t_f_s=1.0)


def test_every_class_is_off_by_default_and_declared():
    s = load_scenario()
    assert tuple(f'fault.{k}' for k in FAULT_CLASS_FIELDS) == KEYS
    assert not fault_active(s.fault)
    for key in KEYS:
        assert key in s.flat()


@pytest.mark.parametrize('key,bad', [('fault.ext_leak_a_ct', -1e-9), ('fault.ext_leak_b_ct', 1.0),
                                     ('fault.supply_drop_pa', -1.0),
                                     ('fault.supply_drop_pa', 7.0e6),   # = P_s - P_r
                                     ('fault.p1_bias_pa', 2e8), ('fault.p2_bias_pa', -2e8),
                                     ('fault.friction_scale', -0.5),
                                     ('fault.valve_gain_scale', 0.0)])
def test_out_of_range_values_name_the_key(key, bad):
    with pytest.raises(ParameterError, match=key.replace('.', r'\.')):
        load_scenario(None, {key: bad})


def test_nothing_changes_before_the_onset(plant):
    base = derivative(0.5, X, 1.0, plant, healthy())
    for name, value in (('ext_leak_a_ct', 3e-8), ('supply_drop_pa', 2e6),
                        ('friction_scale', 3.0), ('valve_gain_scale', 0.5)):
        f = replace(healthy(), **{name: value})
        assert derivative(0.5, X, 1.0, plant, f) == base, name
        assert derivative(2.0, X, 1.0, plant, f) != base, name


def test_external_leak_empties_one_chamber_only(plant):
    t = 3.0
    f = replace(healthy(), ext_leak_a_ct=3e-8)
    eta = fault_profile(t, f)
    qa, qb = external_leak_flows_m3ps(X[2], X[3], t, plant, f)
    assert qa == pytest.approx(eta * 3e-8 * math.sqrt(X[2] - plant.pr_pa)) and qb == 0.0
    d0 = derivative(t, X, 1.0, plant, healthy())
    d1 = derivative(t, X, 1.0, plant, f)
    v1 = plant.v01_m3 + plant.a1_m2 * X[0]
    assert d1[2] - d0[2] == pytest.approx(-plant.beta_e_pa / v1 * qa)   # chamber 1 loses q
    assert d1[3] == d0[3] and d1[1] == d0[1]                          # chamber 2, load: no
    fb = replace(healthy(), ext_leak_b_ct=3e-8)
    d2 = derivative(t, X, 1.0, plant, fb)
    assert d2[2] == d0[2] and d2[3] < d0[3]


def test_external_leak_stops_at_the_return_pressure(plant):
    f = replace(healthy(), ext_leak_a_ct=3e-8, ext_leak_b_ct=3e-8)
    assert external_leak_flows_m3ps(plant.pr_pa, plant.pr_pa - 1e5, 3.0, plant, f) == (0.0, 0.0)


def test_supply_drop_starves_the_supplied_chamber_only(plant):
    t = 3.0
    f = replace(healthy(), supply_drop_pa=2e6)
    eta = fault_profile(t, f)
    d0 = derivative(t, X, 1.0, plant, healthy())
    d1 = derivative(t, X, 1.0, plant, f)
    xv = X[4]
    v1 = plant.v01_m3 + plant.a1_m2 * X[0]
    q1 = plant.kq * xv * math.sqrt(plant.ps_pa - eta * 2e6 - X[2])
    q1_0 = plant.kq * xv * math.sqrt(plant.ps_pa - X[2])
    assert d1[2] - d0[2] == pytest.approx(plant.beta_e_pa / v1 * (q1 - q1_0))
    assert d1[3] == d0[3]                 # x_v > 0: chamber 2 drains to the tank, unaffected


def test_valve_gain_scales_both_metering_edges(plant):
    q = valve_flows_m3ps(0.004, 4e6, 2.5e6, plant, plant.ps_pa, plant.kq)
    q_half = valve_flows_m3ps(0.004, 4e6, 2.5e6, plant, plant.ps_pa, 0.5 * plant.kq)
    assert q_half == pytest.approx((0.5 * q[0], 0.5 * q[1]))
    f = replace(healthy(), valve_gain_scale=0.5, mu=1e6)   # eta = 1 at once
    d0 = derivative(3.0, X, 1.0, plant, healthy())
    d1 = derivative(3.0, X, 1.0, plant, f)
    assert d1[2] < d0[2] and d1[3] > d0[3]


def test_friction_scale_multiplies_coulomb_stiction_and_viscous(plant):
    for v in (-0.3, -0.005, 0.002, 0.2):
        assert friction_n(v, 0.0, plant, 3.0) == pytest.approx(3.0 * friction_n(v, 0.0, plant,
                                                                                1.0))
    karnopp = replace(plant, friction_model='karnopp')
    # stuck: static friction balances the net force up to the scaled f_s
    assert friction_n(0.0, 100.0, karnopp, 3.0) == 100.0
    assert friction_n(0.0, 1000.0, karnopp, 3.0) == pytest.approx(3.0 * karnopp.fs_n)


def test_sensor_bias_moves_the_measurement_not_the_plant():
    s = load_scenario(None, {'fault.p1_bias_pa': 2e5, 'fault.t_f_s': 0.05, 'fault.mu': 1e6})
    ref = load_scenario(None, {})
    a, b = PlantStage(s), PlantStage(ref)
    for k in range(100):
        sa, ta = a.sample(k)
        sb, tb = b.sample(k)
        a.apply(0.5)
        b.apply(0.5)
    assert ta.p1_true_pa == tb.p1_true_pa             # the plant is the same
    assert sa.p1_pa - sa.p2_pa == pytest.approx(tb.p1_true_pa - tb.p2_true_pa + 2e5)
    assert ta.p1_bias_pa == 2e5 and ta.eta == pytest.approx(1.0)
    assert pressure_bias_pa(0.0, s.fault) == (0.0, 0.0)


def test_truth_record_carries_every_class_and_the_external_leak_flow():
    s = load_scenario(None, {'fault.ext_leak_b_ct': 2e-8, 'fault.t_f_s': 0.0})
    stage = PlantStage(s)
    for k in range(50):
        _, truth = stage.sample(k)
        stage.apply(1.0)
    assert truth.ext_leak_b_ct == 2e-8 and truth.ext_leak_a_lpm == 0.0
    assert truth.ext_leak_b_lpm > 0.0 and truth.eta > 0.0
    assert truth.friction_scale == 1.0 and truth.valve_gain_scale == 1.0


def test_live_class_change_starts_now_like_ct():
    stage = PlantStage(load_scenario(None, {'fault.t_f_s': 6.0}))
    for k in range(100):
        stage.sample(k)
        stage.apply(0.0)
    stage.sample(100)
    f = stage.set_fault(supply_drop_pa=1.5e6)
    assert f.supply_drop_pa == 1.5e6 and f.t_f_s == pytest.approx(0.1)
    f = stage.set_fault(supply_drop_pa=1.0e6)        # active: the onset stays
    assert f.t_f_s == pytest.approx(0.1)
    with pytest.raises(ValueError, match='unknown fault fields'):
        stage.set_fault(supply_drop=1.0)
