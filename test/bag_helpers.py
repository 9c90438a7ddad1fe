"""Helpers shared by the test_bag_* tests (messages, rosbags reading, recorder process)."""
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VENV_PYTHON = ROOT / '.venv' / 'bin' / 'python'
STATE_LABEL = 'sample,t_s,y_m,v_mps,a_mps2,p1_pa,p2_pa,xv_a'


def python():
    """The project venv's interpreter (the one running the tests if no venv)."""
    return str(VENV_PYTHON) if VENV_PYTHON.exists() else sys.executable


def state_msg(k):
    """A /hydro/state-like Float64MultiArray for sample ``k`` (values derived from k)."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=STATE_LABEL, size=8, stride=8)]
    msg.data = [float(k), k * 1e-3, 0.1 * k, -2.5, 3.25, 1e6 + k, 2e6 - k, 0.5]
    return msg


def rosbags_messages(bag_dir):
    """{topic: [decoded messages]} and {topic: msgtype} read with the independent rosbags."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    typestore = get_typestore(Stores.ROS2_JAZZY)
    out, types = {}, {}
    with Reader(Path(bag_dir)) as reader:
        for conn in reader.connections:
            types[conn.topic] = conn.msgtype
            out.setdefault(conn.topic, [])
        for conn, _, raw in reader.messages():
            out[conn.topic].append(typestore.deserialize_cdr(raw, conn.msgtype))
    return out, types


def start_recorder(bag_path, log_dir, *params, params_file=None, env=None):
    """Start ``python -m hydro_ftc.ros.recorder_node`` in its own process group.

    ``params`` are ``name:=value`` strings; the log goes to ``log_dir/recorder.log``.
    """
    from hydro_ftc.graph_env import graph_environment
    args = [python(), '-m', 'hydro_ftc.ros.recorder_node', '--ros-args']
    if params_file is not None:
        args += ['--params-file', str(params_file)]
    args += ['-p', f'bag_path:={bag_path}']
    for param in params:
        args += ['-p', param]
    env = graph_environment(env)
    env['PYTHONPATH'] = os.pathsep.join(filter(None, [str(ROOT), env.get('PYTHONPATH')]))
    log = open(Path(log_dir) / 'recorder.log', 'wb')
    return subprocess.Popen(args, cwd=str(ROOT), env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)


def wait_for(predicate, timeout_s, period_s=0.01):
    """Poll ``predicate`` until true; returns its last value (False on timeout)."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value or time.monotonic() > deadline:
            return value
        time.sleep(period_s)


def quiet_domain(candidates=None, listen_s=1.0, exclude=()):
    """A ROS_DOMAIN_ID in which no other node is discovered within ``listen_s``.

    Other test runs on the same machine pick random domains too; recording all topics of a
    shared domain would mix their messages into ours. Returns the first quiet candidate (the
    last one tried if none is quiet).
    """
    import random

    import rclpy
    from rclpy.context import Context
    candidates = list(candidates or random.sample(range(1, 102), 8))
    for domain in candidates:
        if domain in exclude:
            continue
        context = Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            node = rclpy.create_node('bag_domain_probe', context=context)
            time.sleep(listen_s)
            others = [n for n, _ in node.get_node_names_and_namespaces()
                      if n != 'bag_domain_probe']
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
        if not others:
            return domain
    return domain
