"""``hydro-ftc bag export`` and ``read_trace``: the trace out of a bag, read back by pandas,
and the example notebook executed (issue 16 B, "data out")."""
import json
import os
from pathlib import Path

import numpy as np
import pytest

from analysis_helpers import ROOT, cli, run_cli, write_run
from hydro_ftc.analysis.export import column_sources, read_trace
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate
from hydro_ftc.core.topics import TRACE_FIELDS

NOTEBOOK = ROOT / 'docs' / 'examples' / 'bag_to_dataframe.ipynb'


@pytest.fixture(scope='module')
def pd():
    """pandas, imported by the tests that read a frame (not at collection: ~1.5 s in every
    xdist worker)."""
    return pytest.importorskip('pandas')


@pytest.fixture(scope='module')
def sims(scenarios_dir):
    base = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 2.0, 'fault.t_f_s': 1.0})
    return {ctl: (with_overrides(base, {'design.controller': ctl}),)
            + simulate(with_overrides(base, {'design.controller': ctl}))
            for ctl in ('nrc', 'ftc')}


@pytest.fixture(scope='module')
def bags(sims, tmp_path_factory):
    root = tmp_path_factory.mktemp('export')
    out = {}
    for ctl, (scen, trace, _) in sims.items():
        drop = {'/hydro/command': {100, 101}} if ctl == 'ftc' else None
        out[ctl] = write_run(root / ctl, scen, trace, drop=drop)
    return out


@pytest.mark.parametrize('fmt', ['parquet', 'csv'])
def test_export_is_one_row_per_sample_with_named_columns(pd, sims, bags, tmp_path, fmt):
    _, trace, _ = sims['ftc']
    out = tmp_path / f'trace.{fmt}'
    proc = cli(['bag', 'export', str(bags['ftc']), '--format', fmt, '--out', str(out)])
    assert proc.returncode == 0, proc.stderr
    assert f'{len(trace["t_s"])} rows x {len(TRACE_FIELDS)} columns' in proc.stderr
    df = pd.read_parquet(out) if fmt == 'parquet' else pd.read_csv(out)
    assert list(df.columns) == list(TRACE_FIELDS)
    assert len(df) == len(trace['t_s']) == 2000
    assert df['sample'].dtype == np.int64 and (df['sample'] == np.arange(2000)).all()
    for name in ('t_s', 'y_m', 'p1_pa', 'v3', 'vr', 'i_m', 'theta_hat', 'fault_leak_lpm',
                 'y_ref_m', 'ct_true'):
        assert np.array_equal(df[name].to_numpy(), np.asarray(trace[name], float)), name
    # a sample missing from /hydro/command is empty, not invented
    assert df['u_v'].isna().sum() == 2 and np.isnan(df.loc[100, 'u_v'])
    assert not (tmp_path / f'trace.{fmt}.partial').exists()


def test_parquet_names_the_topic_of_each_column(bags, tmp_path):
    import pyarrow.parquet as pq
    out = tmp_path / 't.parquet'
    assert cli(['bag', 'export', str(bags['nrc']), '--out', str(out)]).returncode == 0
    meta = json.loads(pq.read_schema(out).metadata[b'hydro_ftc.sources'])
    assert meta == column_sources()
    assert meta['p1_pa'] == '/hydro/state' and meta['theta_hat'] == '/hydro/controller_status'


def test_export_of_a_missing_bag_says_so(tmp_path):
    proc = run_cli(['bag', 'export', str(tmp_path / 'nope'), '--out', str(tmp_path / 'x.csv')])
    assert proc.returncode == 2 and 'does not exist' in proc.stderr
    assert not (tmp_path / 'x.csv').exists()


def test_read_trace_is_a_dataframe_with_the_run_metrics(pd, sims, bags):
    _, trace, metrics = sims['nrc']
    df = read_trace(bags['nrc'])
    assert isinstance(df, pd.DataFrame) and len(df) == 2000
    assert np.array_equal(df['z1_m'].to_numpy(), trace['z1_m'])
    assert df.attrs['controller'] == 'nrc'
    assert df.attrs['metrics']['first_detection_s'] == metrics['first_detection_s']
    sub = read_trace(bags['nrc'], columns=['t_s', 'v3'])
    assert list(sub.columns) == ['t_s', 'v3']
    with pytest.raises(KeyError, match='not a trace column'):
        read_trace(bags['nrc'], columns=['v4'])


def test_simulate_out_writes_the_trace_with_bag_exports_columns(pd, sims, bags, tmp_path):
    """``hydro-ftc simulate --out DIR`` writes DIR/trace.parquet (and trace_nrc.parquet for the
    comparison run): the table ``bag export`` writes for a graph run of the same scenario -
    the same columns, types and schema metadata - with the offline run's values (issue 29
    item 3)."""
    import pyarrow.parquet as pq
    case1 = ROOT / 'config' / 'scenarios' / 'case1.yaml'
    out = tmp_path / 'sim'
    proc = cli(['simulate', str(case1), '--out', str(out), '--no-plots',
                '--set', 'sim.duration_s=2.0', '--set', 'fault.t_f_s=1.0'])
    assert proc.returncode == 0, proc.stderr
    assert f'trace: {out / "trace.parquet"}' in proc.stderr
    exported = tmp_path / 'bag.parquet'
    assert cli(['bag', 'export', str(bags['nrc']), '--out', str(exported)]).returncode == 0
    assert pq.read_schema(out / 'trace.parquet') == pq.read_schema(exported)
    assert pq.read_schema(out / 'trace.parquet').metadata == pq.read_schema(exported).metadata
    for ctl, name in (('ftc', 'trace.parquet'), ('nrc', 'trace_nrc.parquet')):
        df = pd.read_parquet(out / name)
        _, trace, _ = sims[ctl]
        assert list(df.columns) == list(TRACE_FIELDS) and len(df) == 2000
        assert df['sample'].dtype == np.int64 and (df['sample'] == np.arange(2000)).all()
        for col in TRACE_FIELDS[1:]:
            assert np.array_equal(df[col].to_numpy(), np.asarray(trace[col], float)), col
    # the offline NRC run and the export of a bag of the same run agree column by column
    df, ref = pd.read_parquet(out / 'trace_nrc.parquet'), pd.read_parquet(exported)
    assert np.array_equal(df.to_numpy(), ref.to_numpy())
    # an existing trace is an earlier simulation's entry: replaced only with --force
    again = cli(['simulate', str(case1), '--out', str(out), '--no-plots',
                 '--set', 'sim.duration_s=2.0', '--set', 'fault.t_f_s=1.0'])
    assert again.returncode == 2 and '--force' in again.stderr


@pytest.mark.slow  # starts a Jupyter kernel: ~3 s of CPU
def test_example_notebook_runs_on_two_bags(bags, tmp_path):
    nbformat = pytest.importorskip('nbformat')
    nbclient = pytest.importorskip('nbclient')
    nb = nbformat.read(NOTEBOOK, as_version=4)
    env = {'HYDRO_FTC_BAG_A': str(bags['nrc']), 'HYDRO_FTC_BAG_B': str(bags['ftc'])}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        client = nbclient.NotebookClient(nb, timeout=120, kernel_name='python3',
                                         resources={'metadata': {'path': str(ROOT)}})
        client.execute()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    outputs = [o.get('text', '') for c in nb.cells if c.cell_type == 'code'
               for o in c.get('outputs', []) if o.get('output_type') == 'stream']
    text = '\n'.join(outputs)
    assert '2000 samples; nrc vs ftc' in text
    assert 'first detection (s):' in text
    assert "'NRC':" in text and "'FTC':" in text and 'mm RMS over the last 5 s' in text
    assert Path(NOTEBOOK).read_text().count('"outputs": []') >= 1   # shipped without outputs
