"""Fault isolation in the node graph (issue 17): a live `ros2 param set /plant
fault.supply_drop_pa 1.5e6` on a running graph ends with /hydro/fault_class saying
supply_drop, latched, with its evidence; the per-sample class equals the offline simulator's."""
import json
import time

import numpy as np
import pytest

from graph_support import run_graph, set_parameter
from hydro_ftc.core import isolation, topics
from hydro_ftc.core.engine import ClosedLoop


def test_live_supply_drop_is_isolated_and_latched(tmp_path, probe):
    from std_msgs.msg import String
    from hydro_ftc.ros import qos

    classes = []
    probe.node.create_subscription(String, topics.FAULT_CLASS,
                                   lambda m: classes.append(json.loads(m.data)), qos.LATCHED)
    scenario, graph, _ = run_graph(
        tmp_path, 'fault_free.yaml', {'sim.duration_s': 9.0}, 'live', record=True, probe=probe,
        during=lambda graph: set_parameter(probe, '/plant', 'fault.supply_drop_pa', 1.5e6,
                                       after_sample=3000))
    truth = graph[topics.PLANT_TRUTH]
    onset = float(truth['t_f_s'][-1])
    # set once the probe saw sample 3000; the probe decodes every topic in Python and may
    # lag the lockstep graph by seconds on a loaded host (9 s leave room for that)
    assert truth['supply_drop_pa'][-1] == 1.5e6 and 3.0 <= onset < 7.0
    codes = graph[topics.DETECTOR_STATUS]['fault_class']
    assert isolation.CLASSES[int(codes[-1])] == 'supply_drop'
    # latched, on change: 'none' at the first sample, then the isolated class
    deadline = time.monotonic() + 10.0
    while (not classes or classes[-1]['class'] != 'supply_drop') and \
            time.monotonic() < deadline:
        time.sleep(0.05)
    assert [c['class'] for c in classes] == ['none', 'supply_drop']
    last = classes[-1]
    assert onset < last['t_s'] < onset + 1.5
    assert last['fault_size']['supply_drop_pa'] == pytest.approx(1.5e6, rel=0.35)
    assert last['evidence']['flow']['best'] == 'supply_drop'
    assert last['adapting_theta_hat'] is False
    # the bag has the decisions, and analyze's report shows the class and its evidence
    from hydro_ftc.analysis.analyze import fault_class_decisions, main as analyze
    bag = tmp_path / 'run_live' / 'bag'
    rows = fault_class_decisions(bag)
    assert [r['class'] for r in rows] == ['none', 'supply_drop']
    assert rows[-1]['best flow hypothesis'] == 'supply_drop'
    assert analyze([str(bag), '--out', str(tmp_path / 'report')]) == 0
    html = (tmp_path / 'report' / 'report.html').read_text()
    assert 'Fault isolation' in html and 'supply_drop' in html
    # the same live change offline gives the same class sample for sample
    loop = ClosedLoop(scenario)
    k_set = int(round(onset / scenario.sim.control_period_s))
    offline = []
    for k in range(scenario.n_samples):
        if k == k_set:
            loop.set_fault(supply_drop_pa=1.5e6)
        offline.append(loop.step().detector_status.fault_class)
    np.testing.assert_array_equal(codes, offline)
