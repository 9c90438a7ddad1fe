"""Helpers of the test_analysis_* tests: a run directory (params.yaml + bag) made from a
simulate() trace, with the messages the node graph publishes (hydro_ftc.core.topics layouts)."""
import contextlib
import json
import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from hydro_ftc.core import topics

ROOT = Path(__file__).resolve().parents[1]
VENV_PYTHON = ROOT / '.venv' / 'bin' / 'python'
STATE_TO_COMMAND_NS = 300_000      # synthetic latencies (ns) written into the bag
STATE_TO_STATUS_NS = 150_000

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


LOOP_NODES = ('plant', 'controller', 'detector')
"""The nodes that publish /hydro/run_config in a run (their SPECS groups:
``hydro_ftc.core.node_params.NODE_GROUPS``, the one declaration)."""


def run_config_messages(scenario, graph=None, run_id=None):
    """The /hydro/run_config texts the three nodes of a run of ``scenario`` publish (with
    ``run_id``, as the graph's nodes do since issue 27)."""
    from hydro_ftc.core.node_params import NODE_GROUPS
    from hydro_ftc.core.run_config import encode_run_config
    graph = {'mode': 'realtime', 'continuous': False, **(graph or {})}
    out = []
    for node in LOOP_NODES:
        values = {k: v for k, v in scenario.flat().items() if k.split('.')[0] in NODE_GROUPS[node]}
        out.append(encode_run_config(node, {**values, **graph}, run_id))
    return out


def write_run(run_dir, scenario, trace, drop=None, t0_ns=1_000_000_000,
              batch=topics.DEFAULT_BATCH, corrupt=None, params=True, custom_data=None,
              run_config=None, late=None, run_id=None, latched=None, fault_class=None):
    """Write ``run_dir/params.yaml`` and the bag ``run_dir/bag`` from a simulate() trace.

    Every sample k gives /hydro/state at log time t0 + k T, /hydro/detector_status
    STATE_TO_STATUS_NS later, /hydro/command STATE_TO_COMMAND_NS later, /hydro/fault_flag
    (transient local) at each change; /hydro/plant_truth (with the state) and
    /hydro/controller_status (STATE_TO_STATUS_NS + 1 us after it) are batched as the graph
    publishes them, ``batch`` rows per message logged at the time of its last row, the rest
    in a last message. Message fields come from :mod:`hydro_ftc.core.topics` (the trace has them
    all). ``drop`` = {topic: set of sample indices} leaves rows out; ``corrupt`` =
    {(topic, sample): bytes or callable(bytes) -> bytes} replaces the message that carries
    that sample; ``custom_data`` goes into metadata.yaml (e.g. ``{'use_sim_time': 'true'}`` as
    a lockstep recorder writes it). ``run_config``: texts written on
    /hydro/run_config before the first sample (e.g. :func:`run_config_messages`). ``late`` =
    {1-row topic: set of sample indices}: those rows are written after the last sample instead
    (a recorder that got them seconds late). ``run_id``: the run's statuses (``waiting``
    before the first sample, ``running``, ``done``) on /hydro/run_status and its token in every
    per-sample message, as the graph's plant sends them. ``latched``: ``[(topic, type name,
    CDR bytes)]`` written before everything else (a leftover tool's latched messages, recorded
    as soon as the recorder subscribed). ``fault_class`` = {sample: dict}: a
    /hydro/fault_class message (the dict as JSON, as the detector publishes it) with that
    sample's detector status. CDR by :mod:`hydro_ftc.bag.cdr` (no rclpy).
    """
    from hydro_ftc.core.traffic import run_token
    from hydro_ftc.bag import cdr
    from hydro_ftc.bag.writer import BagWriter

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    if params:
        (run_dir / 'params.yaml').write_text(params_yaml(scenario))
    drop = drop or {}
    corrupt = corrupt or {}
    late = late or {}
    reliable = {'history': 'keep_last', 'depth': 100, 'reliability': 'reliable',
                'durability': 'volatile'}
    latched_qos = {'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
                   'durability': 'transient_local'}
    per_sample = [(topics.STATE_RECORD, 0), (topics.PLANT_TRUTH_RECORD, 0),
                  (topics.DETECTOR_STATUS_RECORD, STATE_TO_STATUS_NS),
                  (topics.CONTROLLER_STATUS_RECORD, STATE_TO_STATUS_NS + 1000),
                  (topics.COMMAND_RECORD, STATE_TO_COMMAND_NS)]
    period_ns = int(round(scenario.sim.control_period_s * 1e9))
    n = len(trace['t_s'])
    cols = {rec.topic: np.column_stack([np.asarray(trace[f], dtype=float) for f in rec.fields])
            for rec, _ in per_sample}

    # A 1-row message is its layout (the same for every row) followed by the row's float64s:
    # encoded once per topic, checked against cdr.encode_rows on the first row, then the
    # rows appended (cdr.encode_rows per row was ~60 % of this function's CPU)
    heads = {}
    token = run_token(run_id) if run_id else 0
    for rec, _ in per_sample:
        if not rec.batched and n:
            row = np.ascontiguousarray(cols[rec.topic][0], dtype='<f8')
            whole = cdr.encode_rows(rec.fields, row, batched=False, token=token)
            heads[rec.topic] = whole[:len(whole) - row.nbytes]
            assert heads[rec.topic] + row.tobytes() == whole, rec.topic
    cols = {topic: np.ascontiguousarray(c, dtype='<f8') for topic, c in cols.items()}

    def out(bag, topic, k, data, log_ns):
        fix = corrupt.get((topic, k))
        if fix is not None:
            data = fix(data) if callable(fix) else fix
        bag.write(topic, data, log_ns)

    with BagWriter(run_dir / 'bag', custom_data=custom_data) as bag:
        for rec, _ in per_sample:
            bag.add_topic(rec.topic, 'std_msgs/msg/Float64MultiArray', reliable)
        bag.add_topic(topics.FAULT_FLAG, 'std_msgs/msg/Bool', latched_qos)
        added = {topics.FAULT_FLAG}
        strings = [(topics.RUN_CONFIG, text) for text in run_config or []]
        if run_id:
            strings.insert(0, (topics.RUN_STATUS, json.dumps({'state': 'waiting',
                                                              'run_id': run_id})))
        early = list(latched or []) + [(t, 'std_msgs/msg/String', cdr.encode_string(text))
                                        for t, text in strings]
        for i, (topic, type_name, data) in enumerate(early):
            if topic not in added:
                bag.add_topic(topic, type_name, latched_qos)
                added.add(topic)
            bag.write(topic, data, t0_ns - 1000 * len(early) + 1000 * i)
        fault_class = fault_class or {}
        if fault_class and topics.FAULT_CLASS not in added:
            bag.add_topic(topics.FAULT_CLASS, 'std_msgs/msg/String', latched_qos)
        pending = {rec.topic: [] for rec, _ in per_sample if rec.batched}
        flag = None
        for k in range(n):
            base = t0_ns + k * period_ns
            for rec, offset in per_sample:
                keep = k not in drop.get(rec.topic, ()) and k not in late.get(rec.topic, ())
                if not rec.batched:
                    if keep:
                        out(bag, rec.topic, k, heads[rec.topic] + cols[rec.topic][k].tobytes(),
                            base + offset)
                    continue
                if keep:
                    pending[rec.topic].append(k)
                rows = pending[rec.topic]
                if rows and (len(rows) == batch or k == n - 1):
                    out(bag, rec.topic, rows[-1], cdr.encode_rows(
                        rec.fields, cols[rec.topic][rows], batched=True, token=token),
                        base + offset)
                    pending[rec.topic] = []
            if k in fault_class:
                bag.write(topics.FAULT_CLASS, cdr.encode_string(json.dumps(fault_class[k])),
                          base + STATE_TO_STATUS_NS + 600)
            new_flag = bool(trace['i_m'][k] > 0.5)
            if new_flag != flag:
                bag.write(topics.FAULT_FLAG, cdr.encode_bool(new_flag),
                          base + STATE_TO_STATUS_NS + 500)
                flag = new_flag
            if run_id and k % 1000 == 0:
                bag.write(topics.RUN_STATUS, cdr.encode_string(json.dumps(
                    {'state': 'running', 'run_id': run_id, 'sample': k})), base + 100)
        end = t0_ns + n * period_ns
        if run_id:
            bag.write(topics.RUN_STATUS, cdr.encode_string(json.dumps(
                {'state': 'done', 'run_id': run_id, 'last_sample': n - 1})), end)
        for topic, samples in late.items():
            for i, k in enumerate(sorted(samples)):
                bag.write(topic, heads[topic] + cols[topic][k].tobytes(), end + i * 1000)
    return run_dir / 'bag'


def run_cli(args, env=None, **kw):
    """Run ``python -m hydro_ftc.app.cli ARGS`` with the repository on PYTHONPATH."""
    from hydro_ftc.graph_env import graph_environment
    env = graph_environment(env)
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(ROOT), env.get('PYTHONPATH')]))
    return subprocess.run([python(), '-m', 'hydro_ftc.app.cli', *args], cwd=str(ROOT), env=env,
                          capture_output=True, text=True, **kw)


def cli(args):
    """``hydro_ftc.app.cli.main(ARGS)`` in this process, as :func:`run_cli` gives it: a
    CompletedProcess with the exit status and what the command printed (stdout, stderr). For
    tests of what a command does, not of the process (a new interpreter importing numpy,
    matplotlib, ... costs ~0.5-1 s per call); run_cli keeps the real process where the
    process is the subject (test_analysis_stream's run without rclpy, a missing bag's exit 2)."""
    from hydro_ftc.app.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:       # argparse's usage errors, as the process exits
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return subprocess.CompletedProcess(['hydro-ftc', *args], code, out.getvalue(),
                                       err.getvalue())


def assert_metrics_equal(a, b, keys=None, rel=1e-12):
    """Equal metrics (None == None, floats to ``rel``) for the keys of the simulator."""
    keys = keys or [k for k in a if k not in ('wall_seconds',)]
    for key in keys:
        va, vb = a[key], b[key]
        if isinstance(va, float) and isinstance(vb, float):
            assert np.isclose(va, vb, rtol=rel, atol=0.0), (key, va, vb)
        else:
            assert va == vb, (key, va, vb)


def live_trace(scenario, steps):
    """The trace of ``scenario`` stepped sample by sample through ``engine.ClosedLoop``, with
    live changes ``steps`` = {sample k: callable(loop)} applied before sample k (what the
    graph's /plant/set_fault, /detector/clear_alarm, ... do): {TRACE_FIELDS name: array}."""
    from hydro_ftc.core.engine import ClosedLoop, trace_row
    loop = ClosedLoop(scenario)
    rows = []
    for k in range(scenario.n_samples):
        if k in steps:
            steps[k](loop)
        rows.append(trace_row(loop.step()))
    arr = np.array(rows)
    return {name: arr[:, i] for i, name in enumerate(topics.TRACE_FIELDS)}
