"""Helpers of the test_analysis_* tests: a run directory (params.yaml + bag) made from a
simulate() trace, with the messages the node graph publishes (hydro_ftc.topics layouts)."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from hydro_ftc import topics

ROOT = Path(__file__).resolve().parents[1]
VENV_PYTHON = ROOT / '.venv' / 'bin' / 'python'
STATE_TO_COMMAND_NS = 300_000      # synthetic latencies (ns) written into the bag
STATE_TO_STATUS_NS = 150_000

# topic -> (fields, trace field of each message field)
_TRUTH_SOURCE = {'q_leak_m3ps': None, 'q_leak_lpm': 'q_leak_lpm', 'ct_true': 'ct_true',
                 'eta': 'eta', 'u_applied_v': 'u_prev'}  # the plant holds u_(k-1) at sample k


def python():
    """The project venv's interpreter (the one running the tests if no venv)."""
    return str(VENV_PYTHON) if VENV_PYTHON.exists() else sys.executable


def params_yaml(scenario):
    """ROS 2 parameter file text holding every parameter of ``scenario`` under ``/**``."""
    tree = {}
    for key, value in scenario.flat().items():
        group, name = key.split('.', 1)
        tree.setdefault(group, {})[name] = value
    return yaml.safe_dump({'/**': {'ros__parameters': tree}}, sort_keys=False)


def _row(trace, k, fields, topic):
    out = []
    for f in fields:
        if topic == topics.PLANT_TRUTH and f in _TRUTH_SOURCE:
            src = _TRUTH_SOURCE[f]
            if src is None:
                out.append(trace['q_leak_lpm'][k] / 60000.0)
            elif src == 'u_prev':
                out.append(trace['u_v'][k - 1] if k > 0 else 0.0)
            else:
                out.append(trace[src][k])
        else:
            out.append(trace[f][k])
    return out


def write_run(run_dir, scenario, trace, drop=None, t0_ns=1_000_000_000,
              batch=topics.DEFAULT_BATCH):
    """Write ``run_dir/params.yaml`` and the bag ``run_dir/bag`` from a simulate() trace.

    Every sample k gives /hydro/state at log time t0 + k T, /hydro/detector_status
    STATE_TO_STATUS_NS later, /hydro/command STATE_TO_COMMAND_NS later, /hydro/fault_flag
    (transient local) at each change; /hydro/plant_truth (with the state) and
    /hydro/controller_status (STATE_TO_STATUS_NS + 1 us after it) are batched as the graph
    publishes them, ``batch`` rows per message logged at the time of its last row, the rest
    in a last message. ``drop`` = {topic: set of sample indices} leaves rows out.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Bool

    from hydro_ftc.bag.writer import BagWriter
    from hydro_ftc.ros.messages import BatchPacker, Packer

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / 'params.yaml').write_text(params_yaml(scenario))
    drop = drop or {}
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    per_sample = [(topics.STATE, topics.STATE_FIELDS, 0),
                  (topics.PLANT_TRUTH, topics.PLANT_TRUTH_FIELDS, 0),
                  (topics.DETECTOR_STATUS, topics.DETECTOR_STATUS_FIELDS, STATE_TO_STATUS_NS),
                  (topics.CONTROLLER_STATUS, topics.CONTROLLER_STATUS_FIELDS,
                   STATE_TO_STATUS_NS + 1000),
                  (topics.COMMAND, topics.COMMAND_FIELDS, STATE_TO_COMMAND_NS)]
    period_ns = int(round(scenario.sim.control_period_s * 1e9))
    with BagWriter(run_dir / 'bag') as bag:
        for topic, _, _ in per_sample:
            bag.add_topic(topic, 'std_msgs/msg/Float64MultiArray', reliable)
        bag.add_topic(topics.FAULT_FLAG, 'std_msgs/msg/Bool', latched)
        packers = {topic: BatchPacker(fields, batch) if topic in topics.BATCHED_TOPICS
                   else Packer(fields) for topic, fields, _ in per_sample}
        flag = None
        n = len(trace['t_s'])
        for k in range(n):
            base = t0_ns + k * period_ns
            for topic, fields, offset in per_sample:
                packer = packers[topic]
                if k not in drop.get(topic, ()):
                    row = [float(v) for v in _row(trace, k, fields, topic)]
                    msg = packer.add(*row) if topic in topics.BATCHED_TOPICS \
                        else packer.pack(*row)
                    if msg is not None:
                        bag.write(topic, serialize_message(msg), base + offset)
                if k == n - 1 and topic in topics.BATCHED_TOPICS:
                    msg = packer.flush()
                    if msg is not None:
                        bag.write(topic, serialize_message(msg), base + offset)
            new_flag = bool(trace['i_m'][k] > 0.5)
            if new_flag != flag:
                bag.write(topics.FAULT_FLAG, serialize_message(Bool(data=new_flag)),
                          base + STATE_TO_STATUS_NS + 500)
                flag = new_flag
    return run_dir / 'bag'


def run_cli(args, env=None, **kw):
    """Run ``python -m hydro_ftc.cli ARGS`` with the repository on PYTHONPATH."""
    from hydro_ftc.graph_env import graph_environment
    env = graph_environment(env)
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(ROOT), env.get('PYTHONPATH')]))
    return subprocess.run([python(), '-m', 'hydro_ftc.cli', *args], cwd=str(ROOT), env=env,
                          capture_output=True, text=True, **kw)


def assert_metrics_equal(a, b, keys=None, rel=1e-12):
    """Equal metrics (None == None, floats to ``rel``) for the keys of the simulator."""
    keys = keys or [k for k in a if k not in ('wall_seconds',)]
    for key in keys:
        va, vb = a[key], b[key]
        if isinstance(va, float) and isinstance(vb, float):
            assert np.isclose(va, vb, rtol=rel, atol=0.0), (key, va, vb)
        else:
            assert va == vb, (key, va, vb)
