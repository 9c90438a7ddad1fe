"""hydro-ftc identify (issue 31 part 2): least squares on (1) and (4) of the project's own plant
with parameters the identification is not told and sensor noise (core/identify.py,
app/identify.py)."""

import numpy as np
import pytest

from analysis_helpers import cli
from driver_bag import EXAMPLE_MAP, write_driver_bag
from hydro_ftc.core.identify import Known, identify
from hydro_ftc.core.params import load_scenario

EXCITATION = 'config/scenarios/excitation.yaml'
MOVED = {'plant.m_kg': 40.0 * 1.25, 'plant.b_nspm': 45.0 * 0.75, 'plant.fc_n': 52.0 * 1.2,
         'plant.fs_n': 78.0 * 1.2, 'plant.beta_e_pa': 2.0e8 * 0.75,
         'plant.cl_m3ps_pa': 8.9e-12 * 1.3, 'plant.kq': 9.92e-6 * 0.8}
"""Table 1 moved by up to +-30 % (the identification is told none of it)."""
NOISE = {'sensor.noise_y_m': 1e-6, 'sensor.noise_v_mps': 1e-3, 'sensor.noise_p1_pa': 2e4,
         'sensor.noise_p2_pa': 2e4, 'sensor.seed': 3}
"""1 um encoder noise, 1 mm/s on the velocity, 0.2 bar on each pressure."""
TARGETS = {'m_kg': 0.05, 'beta_e_pa': 0.05, 'kq': 0.05, 'b_nspm': 0.25, 'fc_n': 0.25,
           'cl_m3ps_pa': 0.25}


def truth(name):
    return {'m_kg': MOVED['plant.m_kg'], 'b_nspm': MOVED['plant.b_nspm'],
            'fc_n': MOVED['plant.fc_n'], 'beta_e_pa': MOVED['plant.beta_e_pa'],
            'cl_m3ps_pa': MOVED['plant.cl_m3ps_pa'], 'kq': MOVED['plant.kq']}[name]


def recording(seconds, extra=None):
    from hydro_ftc.core.batch import simulate_compiled
    s = load_scenario(EXCITATION, {**MOVED, **NOISE, 'sim.duration_s': seconds, **(extra or {})})
    tr, _ = simulate_compiled(s)
    return s, tr


def errors(ident, known):
    out = {}
    for name in TARGETS:
        out[name] = ident.value(name) / truth(name) - 1.0
    return out


def test_identification_reaches_the_targets_on_a_moved_plant_with_noise():
    s, tr = recording(20.0)
    known = Known.of_scenario(load_scenario(EXCITATION))   # the base: Table 1's geometry
    trace = {k: tr[k] for k in ('sample', 'y_m', 'v_mps', 'p1_pa', 'p2_pa')}
    trace['u_v'] = tr['u_applied_v']
    ident = identify(trace, known, 1e-3)
    err = errors(ident, known)
    for name, tol in TARGETS.items():
        assert abs(err[name]) <= tol, (name, err)
    assert abs(ident.value('f_load_n')) < 5.0
    assert ident.warnings == []
    # each interval is the noise's only, and narrow: a few % at most
    for name in ('m_kg', 'beta_e_pa', 'kq'):
        assert ident.estimates[name].rel_half_width < 0.02


def test_a_recording_without_motion_warns_that_it_does_not_excite_the_parameters():
    s, tr = recording(6.0, {'trajectory.sine_amplitude': 0.002})
    known = Known.of_scenario(load_scenario(EXCITATION))
    trace = {k: tr[k] for k in ('sample', 'y_m', 'v_mps', 'p1_pa', 'p2_pa')}
    trace['u_v'] = tr['u_applied_v']
    ident = identify(trace, known, 1e-3)
    assert ident.warnings, ident.estimates
    assert any('does not excite it enough' in w for w in ident.warnings)


def test_identify_writes_a_parameter_file_simulate_and_the_nodes_take(tmp_path):
    _, tr = recording(12.0)
    bag = write_driver_bag(tmp_path / 'bag', tr)
    out = tmp_path / 'id.yaml'
    res = cli(['identify', str(bag), '--map', str(EXAMPLE_MAP), '--params', EXCITATION,
               '--out', str(out)])
    assert res.returncode == 0, res.stderr
    assert 'mass m (kg)' in res.stdout and 'residual, motion equation' in res.stdout
    s = load_scenario(out)       # the loader of simulate and of the nodes' parameter files
    assert abs(s.plant.m_kg / MOVED['plant.m_kg'] - 1) < 0.05
    assert abs(s.plant.kq / MOVED['plant.kq'] - 1) < 0.05
    assert s.plant.fc_n == s.plant.fs_n
    assert s.design.a_f_n == pytest.approx(s.plant.fc_n / np.arctan(np.inf))   # S_f = atan
    assert (tmp_path / 'id_report' / 'fit.png').stat().st_size > 10_000
    assert '95 %' in out.read_text()
    from hydro_ftc.core.node_params import load_node_values   # as --ros-args --params-file
    for node in ('controller', 'detector'):
        values = load_node_values(node, ['--ros-args', '--params-file', str(out)])
        assert values['plant.kq'] == s.plant.kq and values['design.a_f_n'] == s.design.a_f_n
    again = cli(['identify', str(bag), '--map', str(EXAMPLE_MAP), '--params', EXCITATION,
                 '--out', str(out)])
    assert again.returncode == 2 and 'exists; pass --force' in again.stderr


def test_a_too_short_recording_is_refused_in_one_line(tmp_path):
    _, tr = recording(1.0)
    bag = write_driver_bag(tmp_path / 'bag', tr)
    res = cli(['identify', str(bag), '--map', str(EXAMPLE_MAP), '--out',
               str(tmp_path / 'x.yaml')])
    assert res.returncode == 2
    assert res.stderr.count('\n') == 1 and 'identification needs at least' in res.stderr
    assert not (tmp_path / 'x.yaml').exists()


def test_identify_reads_a_hydro_ftc_bag_without_a_mapping(tmp_path):
    from analysis_helpers import write_run
    s, tr = recording(8.0)
    write_run(tmp_path / 'run', s, tr)
    out = tmp_path / 'id.yaml'
    res = cli(['identify', str(tmp_path / 'run' / 'bag'), '--out', str(out)])
    assert res.returncode == 0, res.stderr
    got = load_scenario(out)
    for key in ('plant.m_kg', 'plant.beta_e_pa', 'plant.kq'):
        assert abs(getattr(got.plant, key.split('.')[1]) / MOVED[key] - 1) < 0.05, key


def test_a_hydro_ftc_bag_with_a_fault_in_force_is_named_not_identified_silently(tmp_path):
    """identify assumes a fault-free recording: a project bag whose recorded truth holds a
    leak says so, with the onset (a careless user identifies from the Case 2 bag)."""
    from analysis_helpers import write_run
    s, tr = recording(4.0, {'fault.ct': 1e-7, 'fault.t_f_s': 2.0})
    write_run(tmp_path / 'run', s, tr)
    res = cli(['identify', str(tmp_path / 'run' / 'bag'), '--out', str(tmp_path / 'id.yaml')])
    assert res.returncode == 0, res.stderr
    line = next(x for x in res.stderr.splitlines() if 'fault in force' in x)
    assert 't = 2.00' in line and 'fault-free' in line, line
