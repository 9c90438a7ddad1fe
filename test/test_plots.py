"""Figures and report of a short offline run (hydro_ftc.analysis.plots; no ROS)."""
import numpy as np
import pytest

from hydro_ftc.analysis import plots
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


@pytest.fixture(scope='module')
def runs():
    base = with_overrides(load_scenario(), {'fault.ct': 4.5e-7, 'fault.t_f_s': 1.0,
                                            'sim.duration_s': 2.0})
    out = {}
    for ctl in ('nrc', 'ftc'):
        out[ctl.upper()] = simulate(with_overrides(base, {'design.controller': ctl}))
    return out


def _is_png(path):
    data = path.read_bytes()
    return len(data) > 1000 and data[:8] == PNG_MAGIC


def test_fault_onset_is_the_recorded_truth(runs):
    trace, _ = runs['FTC']
    assert plots.fault_onset(trace) == pytest.approx(1.0, abs=1e-12)
    free = dict(trace, ct_true=np.zeros_like(trace['ct_true']))
    assert plots.fault_onset(free) is None


def test_decimator_envelope_keeps_extremes(runs):
    trace, _ = runs['FTC']
    dec = plots.Decimator(2.0, points=50, period_s=1e-3)
    n = len(trace['t_s'])
    for i in range(0, n, 333):
        dec.add({k: v[i:i + 333] for k, v in trace.items()})
    env = dec.result()
    assert len(env['t_s']) <= 2 * 51
    for name in ('z1_m', 'v3', 'u_v'):
        assert np.nanmax(env[name]) == np.max(trace[name])
        assert np.nanmin(env[name]) == np.min(trace[name])


def test_single_figures(runs, tmp_path):
    trace, _ = runs['FTC']
    paths = [plots.plot_detection(trace, tmp_path / 'd.png', 'short'),
             plots.plot_tracking({k: v[0] for k, v in runs.items()}, tmp_path / 't.png'),
             plots.plot_theta(trace, 4.5e-7, tmp_path / 'th.png'),
             plots.plot_input({k: v[0] for k, v in runs.items()}, tmp_path / 'u.png'),
             plots.plot_leakage(trace, tmp_path / 'l.png')]
    for p in paths:
        assert _is_png(p), p


def test_plot_run_and_report(runs, tmp_path):
    traces = {k: v[0] for k, v in runs.items()}
    metrics = {k: v[1] for k, v in runs.items()}
    figs = plots.plot_run(traces, tmp_path, 'short case')
    assert len(figs) == 2 + 4 * len(traces)  # + 4 per run (pressures too)
    assert len(set(figs)) == len(figs)
    for p in figs:
        assert p.exists() and _is_png(p), p
    html_path = plots.write_report(tmp_path, 'short case', metrics, figs,
                                   extra_sections={'timing': {'latency': {'median_s': 1e-4}},
                                                   'notes': 'free text'})
    html = html_path.read_text()
    md = (tmp_path / 'report.md').read_text()
    assert html.count('data:image/png;base64,') == len(figs)
    for key in ('first_detection_s', 'theta_hat_final', 'timing', 'latency.median_s'):
        assert key in html and key in md
    assert '| metric | NRC | FTC |' in md
    for p in figs:
        assert f'({p.name})' in md
