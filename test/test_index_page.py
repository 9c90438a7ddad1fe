"""One page that links every output (issue 28 section 3): ``index.html`` in a run folder
(``hydro-ftc run`` at its end, ``analyze`` into RUN/report again) and in a campaign's --out,
written through hydro_ftc/output.py, every link resolving, its full file:// address printed."""
import json
import re
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import pytest

from analysis_helpers import cli, write_run
from hydro_ftc import index_page
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate
from hydro_ftc.output import RUN_FORMAT, OutputError


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.hrefs = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == 'a':
            self.hrefs.append(attrs['href'])
        if tag == 'img':
            self.hrefs.append(attrs['src'])


def _links(page):
    parser = _Links()
    parser.feed(Path(page).read_text(encoding='utf-8'))
    return [unquote(h).rstrip('/') for h in parser.hrefs]


def _assert_links_resolve(page):
    links = _links(page)
    assert links and all((Path(page).parent / h).exists() for h in links), links
    assert not any(h.startswith('/') or ':' in h for h in links), links   # relative only
    return set(links)


@pytest.fixture(scope='module')
def run_dir(scenarios_dir, tmp_path_factory):
    """A run folder as ``hydro-ftc run`` leaves it: run.json, params.yaml, graph.yaml, bag/,
    logs/ (a 0.6 s Case 1 trace written as the graph records it)."""
    scen = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 0.6, 'fault.t_f_s': 0.3})
    trace, _ = simulate(scen)
    d = write_run(tmp_path_factory.mktemp('out') / 'run', scen, trace).parent
    (d / 'run.json').write_text(json.dumps({'format': RUN_FORMAT, 'scenario': 'case1',
                                            'mode': 'lockstep', 'final_status': 'done',
                                            'ok': True}))
    (d / 'graph.yaml').write_text('# hydro_ftc graph\n')
    (d / 'logs').mkdir()
    for node in ('recorder', 'plant', 'controller', 'detector'):
        (d / 'logs' / f'{node}.log').write_text(f'{node} output\n')
    (d / 'logs' / 'ros').mkdir()
    return d


def test_run_index_links_every_output_of_the_run(run_dir):
    page = index_page.write_run_index(run_dir)
    assert page == run_dir.resolve() / 'index.html'
    links = _assert_links_resolve(page)
    assert {'bag', 'bag/metadata.yaml', 'run.json', 'params.yaml', 'graph.yaml',
            'logs/plant.log', 'logs/controller.log', 'logs/detector.log', 'logs/recorder.log',
            'logs/ros'} <= links
    assert any(re.fullmatch(r'bag/.*\.mcap', h) for h in links), links
    text = page.read_text(encoding='utf-8')
    assert index_page.MARK in text and 'lockstep run of case1: done, ok: true' in text
    # before analyze: no report linked, and the page says how to make one
    assert not any(h.startswith('report/') for h in links)
    assert f'hydro-ftc analyze {run_dir.resolve()} --out {run_dir.resolve() / "report"}' in text


def test_analyze_into_the_run_folder_rewrites_its_index_with_the_report(run_dir):
    """main.sh's analyze (RUN/report): the run's page then links the report, and analyze
    prints the page's full file:// address last."""
    index_page.write_run_index(run_dir)
    res = cli(['analyze', str(run_dir / 'bag'), '--out', str(run_dir / 'report'), '--force'])
    assert res.returncode == 0, res.stderr
    page = run_dir.resolve() / 'index.html'
    last = res.stderr.strip().splitlines()[-1]
    assert last == f'index: {page.as_uri()}', res.stderr
    links = _assert_links_resolve(page)
    assert {'report/report.html', 'report/metrics.json', 'run.json', 'bag'} <= links
    assert 'first detection:' in page.read_text(encoding='utf-8')


def test_analyze_elsewhere_writes_no_index(run_dir, tmp_path):
    res = cli(['analyze', str(run_dir / 'bag'), '--out', str(tmp_path / 'rep'), '--no-plots'])
    assert res.returncode == 0, res.stderr
    assert 'index:' not in res.stderr and not (tmp_path / 'index.html').exists()


def test_a_foreign_index_is_never_replaced(tmp_path, run_dir):
    d = tmp_path / 'site'
    d.mkdir()
    (d / 'index.html').write_text('<html>my own page</html>')
    with pytest.raises(OutputError, match='not written by hydro-ftc'):
        index_page.write_run_index(d)
    assert (d / 'index.html').read_text() == '<html>my own page</html>'
    said = []
    assert index_page.announce(index_page.write_run_index, d, said.append) is None
    assert said and said[0].startswith('warning: ') and len(said) == 1
    link = tmp_path / 'linked'
    link.mkdir()
    (link / 'index.html').symlink_to(d / 'index.html')
    with pytest.raises(OutputError):
        index_page.write_run_index(link)
    assert (d / 'index.html').read_text() == '<html>my own page</html>'


def test_the_page_is_written_through_the_output_module(tmp_path, monkeypatch):
    calls = []
    real = index_page.write_text

    def spy(out, text, inputs=(), force=False):
        calls.append(Path(out))
        return real(out, text, inputs, force)

    monkeypatch.setattr(index_page, 'write_text', spy)
    index_page.write_campaign_index(tmp_path, 'x')
    index_page.write_campaign_index(tmp_path, 'x')       # its own page: replaced
    assert calls == [tmp_path.resolve() / 'index.html'] * 2
    assert [p.name for p in tmp_path.iterdir()] == ['index.html']   # nothing staged is left


def test_campaign_index_links_report_table_and_figures(tmp_path, scenarios_dir):
    """``hydro-ftc campaign --out DIR`` ends with DIR/index.html and its file:// address."""
    spec = tmp_path / 'spec.yaml'
    spec.write_text(f'name: tiny\nbase: {scenarios_dir / "case1.yaml"}\nset:\n'
                    f'  sim.duration_s: 0.2\n  fault.t_f_s: 0.1\nrepetitions: 2\n')
    out = tmp_path / 'camp'
    res = cli(['campaign', str(spec), '--out', str(out), '--quiet'])
    assert res.returncode == 0, res.stderr
    page = out.resolve() / 'index.html'
    assert res.stderr.strip().splitlines()[-1] == f'hydro-ftc campaign: index: {page.as_uri()}'
    links = _assert_links_resolve(page)
    assert {'report.html', 'results.csv', 'results.schema.json', 'summary.json',
            'campaign.json', 'spec.yaml'} <= links
    figures = sorted(f'figures/{p.name}' for p in (out / 'figures').glob('*.png'))
    assert figures and set(figures) <= links
    assert '2 runs (2 new in this session)' in page.read_text(encoding='utf-8')


def test_index_of_a_folder_that_is_neither(tmp_path, capsys):
    assert index_page.main([str(tmp_path)]) == 2
    assert 'neither a hydro-ftc run folder' in capsys.readouterr().err


@pytest.mark.graph
def test_hydro_ftc_run_ends_with_the_address_of_its_index(tmp_path, scenarios_dir):
    """``hydro-ftc run --out DIR`` (lockstep, recorder on, --quiet) ends with the full
    file:// address of DIR/index.html, which links the bag, run.json, params and logs."""
    import subprocess
    import sys

    from hydro_ftc.graph_env import graph_environment
    out = tmp_path / 'run'
    res = subprocess.run([sys.executable, '-m', 'hydro_ftc.app.cli', 'run',
                          str(scenarios_dir / 'fault_free.yaml'), '--set', 'sim.duration_s=0.5',
                          '--out', str(out), '--quiet'], env=graph_environment(),
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    page = out.resolve() / 'index.html'
    assert res.stderr.strip().splitlines()[-1] == f'[hydro-ftc run] index: {page.as_uri()}'
    links = _assert_links_resolve(page)
    # lockstep: the loop nodes composed in one process by default, its log logs/graph.log
    assert {'bag', 'bag/metadata.yaml', 'run.json', 'params.yaml', 'graph.yaml',
            'logs/graph.log'} <= links
