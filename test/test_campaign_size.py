"""A campaign says how many runs its spec makes before running it, and a spec of more runs
than fit in memory is refused at once instead of growing memory silently (issue 14 item 9)."""
import resource
import subprocess
import sys
import textwrap

import pytest

from hydro_ftc.campaign import expand as ex
from hydro_ftc.campaign.spec import SpecError, load_spec

from conftest import ROOT

HANG_S = 300  # against hangs only


def _spec(tmp_path, text):
    p = tmp_path / 'spec.yaml'
    p.write_text(textwrap.dedent(text))
    return p


def test_count_runs_equals_the_expansion(tmp_path):
    spec = load_spec(_spec(tmp_path, '''\
        name: x
        repetitions: 3
        points: [{fault.ct: 1.0e-7}, {fault.ct: 2.0e-7}]
        grid: {fault.mu: [1.0, 5.0, 10.0]}
        random: {n: 4, params: {detector.persistence_s: {uniform: [0.001, 0.01]}}}
        '''))
    total, text = ex.count_runs(spec)
    assert total == len(ex.expand(spec)) == 2 * 3 * 4 * 3
    assert text == '2 points x 3 grid combinations x 4 random samples x 3 repetitions'


def test_a_spec_that_does_not_fit_is_refused_before_anything_is_built(tmp_path):
    spec = load_spec(_spec(tmp_path, '''\
        name: x
        repetitions: 10000
        grid: {fault.mu: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]}
        '''))
    assert ex.check_run_count(spec, available=2 ** 34) == 100_000
    with pytest.raises(SpecError, match=r'makes 100,000 runs .* only 2,048 fit'):
        ex.check_run_count(spec, available=16 * 2 ** 20)


def test_ten_million_runs_are_refused_at_once_with_the_count(tmp_path):
    """The spec of the report (10^7 runs): main 47d9135 grew 277 -> 854 MB in 40 s without a
    word; now: exit 2 before the expansion, the count in the message, little memory."""
    p = _spec(tmp_path, '''\
        name: huge
        repetitions: 1000000
        grid: {fault.mu: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]}
        set: {sim.duration_s: 1.0}
        ''')

    def limit_memory():  # 2 GiB of address space: an expansion of 10^7 runs cannot fit
        resource.setrlimit(resource.RLIMIT_AS, (2 * 2 ** 30, 2 * 2 ** 30))

    res = subprocess.run([sys.executable, '-m', 'hydro_ftc.app.cli', 'campaign', str(p),
                          '--out', str(tmp_path / 'out'), '--quiet'], cwd=ROOT,
                         capture_output=True, text=True, timeout=HANG_S,
                         preexec_fn=limit_memory)
    assert res.returncode == 2, res.stderr[-2000:]
    assert 'the spec makes 10,000,000 runs (1 point x 10 grid combinations x 1,000,000 ' \
           'repetitions)' in res.stderr
    assert 'Traceback' not in res.stderr and not (tmp_path / 'out').exists()


def test_dry_run_says_the_count_and_runs_nothing(tmp_path):
    res = subprocess.run([sys.executable, '-m', 'hydro_ftc.app.cli', 'campaign',
                          str(ROOT / 'config' / 'campaigns' / 'smoke.yaml'), '--dry-run',
                          '--out', str(tmp_path / 'out')], cwd=ROOT, capture_output=True,
                         text=True, timeout=HANG_S)
    assert res.returncode == 0, res.stderr
    assert 'smoke: 4 runs (4 points x 1 repetition)' in res.stderr
    assert not (tmp_path / 'out').exists()
