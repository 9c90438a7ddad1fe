"""Short CI variant of benchmarks/bench_soak.py: a 20 s realtime run, one live inject/clear
cycle (fault.ct via SetParameters, /plant/clear_fault, /detector/clear). Behavioural asserts
only (the transitions are in the bag, every process exits 0); no wall-clock limits."""
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'benchmarks'))

pytestmark = pytest.mark.slow  # (graph: conftest.py)


def failure_text(res, lines):
    """The whole report of a soak for its failure message, one item a line (a tuple in an
    assert message came out as one line with escaped newlines, cut in the summary): the
    benchmark's report, every result (actions with their plant time, service answers, the
    I_m transitions), then the run directory: run.json's outcome and node diagnostics, the
    bag's rows per topic from which sample to which and the first one missing, the logs' ends."""
    import json

    from graph_support import run_report
    out = list(lines)
    out += [f'result {key}: {json.dumps(value, default=str)}' for key, value in res.items()]
    out.append(run_report(res['out']))
    return '\n'.join(out)


def test_soak_one_inject_clear_cycle(tmp_path):
    import bench_soak
    lines = []
    res = bench_soak.soak(20.0, period=20.0, hold=4.0, settle=5.0, first=4.0, rss_every=1.0,
                          out=tmp_path / 'soak', log=lines.append)
    bench_soak.report(res, out=lines.append)
    text = failure_text(res, lines)
    assert res['run_exit_code'] == 0, text
    assert res['exit_codes'] and set(res['exit_codes'].values()) == {0}, text
    actions = [a for _, _, a in res['actions']]
    assert actions == ['inject', 'clear_fault', 'detector_clear'], text
    assert all(ok for _, _, ok, _ in res['service_results']), res['service_results']
    # the bag holds one /hydro/detector_status a /hydro/state sample of the whole 20 s run
    # (samples 0..19999; a realtime plant may skip a tick: then that sample is missing from
    # every topic, and the detector counts it), as many as the detector says it processed
    import json

    from graph_support import bag_coverage
    from hydro_ftc.core import topics
    cov = bag_coverage(Path(res['out']) / 'bag')
    rows, first, last, _ = cov[topics.DETECTOR_STATUS]
    assert cov[topics.DETECTOR_STATUS] == cov[topics.STATE], text
    assert (first, last) == (0, 19999), text
    det = json.loads((Path(res['out']) / 'run.json').read_text())['node_summaries']['detector']
    assert rows == det['processed'] == 20000 - det['samples_missing'], text
    assert res['detector_status_rows'] == rows, text
    assert res['every_injection_detected'] and res['every_clear_seen'], text
    assert {'plant', 'controller', 'detector', 'recorder'} <= set(res['rss_mb']), text
    # the plant's latency windows (/diagnostics at 4 Hz of wall time, a realtime run: at
    # least the run's 20 s of them), each summary a median at or below its p99
    lat = res['latency_ms']
    assert lat['windows'] >= 40, text
    assert lat['median_first_10pct'] <= lat['p99_first_10pct'], text
    assert lat['median_last_10pct'] <= lat['p99_last_10pct'], text
