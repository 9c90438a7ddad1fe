"""Short CI variant of benchmarks/bench_soak.py: a 20 s realtime run, one live inject/clear
cycle (fault.ct via SetParameters, /plant/clear_fault, /detector/clear). Behavioural asserts
only (the transitions are in the bag, every process exits 0); no wall-clock limits."""
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'benchmarks'))

pytestmark = [pytest.mark.graph, pytest.mark.slow]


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
    assert res['detector_status_rows'] > 0, text
    assert res['every_injection_detected'] and res['every_clear_seen'], text
    assert {'plant', 'controller', 'detector', 'recorder'} <= set(res['rss_mb']), text
    assert res['latency_ms']['windows'] > 0, text
