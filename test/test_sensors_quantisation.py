"""Pressure quantisation per channel (issue 13 item 3): P1 and P2 are two transducers, each
with its own ADC step (sensor.quant_p1_pa, sensor.quant_p2_pa)."""
import pytest

from hydro_ftc.core.params import ParameterError, SensorParams, load_scenario
from hydro_ftc.core.sensors import initial_estimator_state, measure, sensors_enabled

NO_NOISE = [0.0] * 5


def test_each_pressure_channel_has_its_own_step():
    sp = SensorParams(quant_p1_pa=1000.0, quant_p2_pa=0.0)
    *_, p1, p2, _ = measure(sp, 1e-3, 0.0, 0.0, 0.0, 1234567.0, 7654321.0, NO_NOISE,
                            initial_estimator_state())
    assert p1 == 1235000.0 and p2 == 7654321.0
    sp = SensorParams(quant_p1_pa=0.0, quant_p2_pa=5e4)
    *_, p1, p2, _ = measure(sp, 1e-3, 0.0, 0.0, 0.0, 1234567.0, 7654321.0, NO_NOISE,
                            initial_estimator_state())
    assert p1 == 1234567.0 and p2 == 7650000.0
    assert sensors_enabled(SensorParams(quant_p2_pa=1.0))


def test_the_keys_are_declared_and_the_old_shared_key_is_refused():
    scen = load_scenario(None, {'sensor.quant_p1_pa': 2e3, 'sensor.quant_p2_pa': 1e4})
    assert (scen.sensor.quant_p1_pa, scen.sensor.quant_p2_pa) == (2e3, 1e4)
    with pytest.raises(ParameterError, match='quant_p'):
        load_scenario(None, {'sensor.quant_p_pa': 2e3})
    with pytest.raises(ParameterError, match='quant_p2_pa'):
        load_scenario(None, {'sensor.quant_p2_pa': -1.0})
