"""End-to-end: the ``recorder`` process records what this test process publishes.

The recorder runs as a subprocess (``python -m hydro_ftc.ros.recorder_node``) on this test's
own ROS_DOMAIN_ID with localhost-only discovery. Publishing starts only after the recorder's
subscriptions matched (``get_subscription_count``); the recorder is stopped only after its
/diagnostics status reports it received everything. Timeouts only guard against hangs.
"""
import os
import random
import signal
import threading
import time

import pytest
import yaml
from bag_helpers import ROOT, quiet_domain, rosbags_messages, start_recorder, state_msg, wait_for


import rclpy  # noqa: E402  (after the graph environment is set)
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile  # noqa: E402
from rclpy.task import Future  # noqa: E402
from std_msgs.msg import Bool, Float64MultiArray  # noqa: E402

from hydro_ftc.core import topics  # noqa: E402
from hydro_ftc.bag import repair  # noqa: E402
from hydro_ftc.ros.spin import spin  # noqa: E402


N = 3000
RATE_HZ = 1000.0
FLAG_EVERY = 100
FLAGS_BEFORE = 5
TIMEOUT_S = 60.0


@pytest.fixture(scope='module')
def domain():
    """This module's ROS_DOMAIN_ID: the one set if no other node runs there, else a quiet one.

    Recording all topics of a domain shared with a concurrent test run would mix its messages
    into ours.
    """
    current = int(os.environ['ROS_DOMAIN_ID'])
    os.environ['ROS_DOMAIN_ID'] = str(quiet_domain([current] + random.sample(range(1, 102), 8)))
    return int(os.environ['ROS_DOMAIN_ID'])


@pytest.fixture
def graph(domain):
    """A test node with a state and a transient-local fault-flag publisher, spun in a thread.

    Yields (node, state_pub, flag_pub, status) where ``status`` holds the recorder's latest
    per-topic counts from /diagnostics.
    """
    own_init = not rclpy.ok()
    if own_init:
        rclpy.init()
    node = rclpy.create_node('bag_test_publisher')
    state_pub = node.create_publisher(Float64MultiArray, topics.STATE, 100)
    flag_pub = node.create_publisher(
        Bool, topics.FAULT_FLAG,
        QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    status = {}

    def on_status(msg):
        for entry in msg.status:
            if entry.name.startswith('recorder'):
                status.update({kv.key: kv.value for kv in entry.values})
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_status, 10)
    stop = Future()
    thread = threading.Thread(target=spin, args=(node,), kwargs={'stop_future': stop,
                                                                 'chunk_s': 0.1}, daemon=True)
    thread.start()
    try:
        yield node, state_pub, flag_pub, status
    finally:
        stop.set_result(True)
        thread.join(10)
        node.destroy_node()
        if own_init:
            rclpy.try_shutdown()


def publish_run(state_pub, flag_pub, n, on_sample=None):
    """Publish n states at 1 kHz (paced on the monotonic clock) and a flag every 100 samples.

    Returns the number of flags published. ``on_sample(k)`` is called after sample k.
    """
    flags = 0
    next_t = time.monotonic()
    for k in range(n):
        state_pub.publish(state_msg(k))
        if k % FLAG_EVERY == 0:
            flag_pub.publish(Bool(data=(k // FLAG_EVERY) % 2 == 0))
            flags += 1
        if on_sample is not None and on_sample(k):
            break
        next_t += 1.0 / RATE_HZ
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    return flags


def wait_matched(proc, state_pub, flag_pub):
    matched = wait_for(lambda: proc.poll() is not None or (
        state_pub.get_subscription_count() > 0 and flag_pub.get_subscription_count() > 0),
        TIMEOUT_S)
    assert proc.poll() is None, 'recorder exited early'
    assert matched, 'recorder did not subscribe'


def stop(proc, signum):
    os.killpg(proc.pid, signum)
    return proc.wait(TIMEOUT_S)


def read_log(tmp_path):
    return (tmp_path / 'recorder.log').read_text(errors='replace')


def test_a_record_topic_listed_before_its_log_waits_for_the_log(monkeypatch):
    """Discovery lists a node's endpoints in any order: a lockstep record topic (or
    /hydro/residual) seen without its log is left for ``LOG_WAIT_S`` (its log comes within it
    in lockstep; taken from the topic, the record costs the loop a delivery per sample and the
    bag is not taken from the log - test_end_to_end failed so in CI), then subscribed itself
    (realtime: no log ever comes). Topics of no log never wait."""
    from types import SimpleNamespace
    from hydro_ftc.ros import recorder_node as rn
    now = [100.0]
    monkeypatch.setattr(rn, 'time', SimpleNamespace(monotonic=lambda: now[0]))
    me = SimpleNamespace(_seen_without_log={})

    def waits(topic, *also):
        return rn.RecorderNode._log_may_come(me, topic, dict.fromkeys((topic,) + also))
    assert waits(topics.STATE) and waits(topics.RESIDUAL)
    assert not waits(topics.FAULT_FLAG)
    now[0] += 0.9 * rn.LOG_WAIT_S
    assert waits(topics.STATE)
    assert not waits(topics.STATE, topics.LOG_TOPIC_OF[topics.STATE])  # the log came
    assert not waits(topics.RESIDUAL, topics.LOG_TOPIC_OF[topics.DETECTOR_STATUS])
    assert waits(topics.COMMAND)  # first seen now: its own wait
    now[0] += 0.2 * rn.LOG_WAIT_S
    assert not waits(topics.STATE) and not waits(topics.RESIDUAL)  # no log came: the topic
    assert waits(topics.COMMAND)


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_recorder_records_everything(graph, tmp_path, signum):
    node, state_pub, flag_pub, status = graph
    for _ in range(FLAGS_BEFORE):  # latched: a transient-local recorder must get them too
        flag_pub.publish(Bool(data=False))
    bag = tmp_path / 'bag'
    proc = start_recorder(bag, tmp_path, 'compression:=zstd', params_file=ROOT / 'config' /
                          'recorder.yaml')
    try:
        wait_matched(proc, state_pub, flag_pub)
        flags = FLAGS_BEFORE + publish_run(state_pub, flag_pub, N)
        wait_for(lambda: status.get(topics.STATE) == str(N) and
                 status.get(topics.FAULT_FLAG) == str(flags), TIMEOUT_S)
    finally:
        rc = stop(proc, signum)
    assert rc == 0, read_log(tmp_path)

    messages, types = rosbags_messages(bag)
    assert types[topics.STATE] == 'std_msgs/msg/Float64MultiArray'
    assert types[topics.FAULT_FLAG] == 'std_msgs/msg/Bool'
    assert len(messages[topics.STATE]) == N
    assert len(messages[topics.FAULT_FLAG]) == flags
    assert [int(m.data[0]) for m in messages[topics.STATE]] == list(range(N))
    assert list(messages[topics.STATE][-1].data) == list(state_msg(N - 1).data)
    assert [m.data for m in messages[topics.FAULT_FLAG]] == [False] * FLAGS_BEFORE + [
        (k // FLAG_EVERY) % 2 == 0 for k in range(0, N, FLAG_EVERY)]

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert counts[topics.STATE]['message_count'] == N
    assert counts[topics.FAULT_FLAG]['message_count'] == flags
    flag_qos = counts[topics.FAULT_FLAG]['topic_metadata']['offered_qos_profiles']
    assert [q['durability'] for q in flag_qos] == ['transient_local']
    assert meta['custom_data']['mcap_chunk_compression'] == 'zstd'


def test_recorder_sigkill_then_repair(graph, tmp_path):
    node, state_pub, flag_pub, status = graph
    bag = tmp_path / 'bag'
    proc = start_recorder(bag, tmp_path, 'flush_interval_s:=0.2', 'chunk_size_bytes:=65536')
    killed_at = []

    def kill_midway(k):
        # Kill once the recorder reported a few written chunks, at least half-way through.
        if k >= N // 2 and int(status.get('chunks', '0')) >= 2:
            os.killpg(proc.pid, signal.SIGKILL)
            killed_at.append(k)
            return True
        return False

    try:
        wait_matched(proc, state_pub, flag_pub)
        publish_run(state_pub, flag_pub, N, on_sample=kill_midway)
    finally:
        if proc.poll() is None and not killed_at:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(TIMEOUT_S)
    assert killed_at, 'recorder never reported a written chunk'
    assert proc.returncode == -signal.SIGKILL
    assert not (bag / 'metadata.yaml').exists()

    assert repair.repair_main([str(bag)]) == 0
    messages, _ = rosbags_messages(bag)
    states = messages[topics.STATE]
    assert 0 < len(states) <= killed_at[0] + 1
    assert [int(m.data[0]) for m in states] == list(range(len(states)))
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == sum(len(m) for m in messages.values())


def test_recorder_log_time_is_sim_time(graph, tmp_path):
    """With use_sim_time the log time of every message is the /clock time (here >= 100 s)."""
    from rosgraph_msgs.msg import Clock
    node, state_pub, flag_pub, status = graph
    clock_pub = node.create_publisher(Clock, topics.CLOCK, 10)
    sim_start_ns, n = 100_000_000_000, 1000

    def tick(k):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(sim_start_ns + k * 1_000_000, 1_000_000_000)
        clock_pub.publish(msg)

    bag = tmp_path / 'bag'
    proc = start_recorder(bag, tmp_path, 'use_sim_time:=true',
                          f'topics:=[{topics.STATE},{topics.FAULT_FLAG}]')
    try:
        wait_matched(proc, state_pub, flag_pub)
        wait_for(lambda: clock_pub.get_subscription_count() > 0, TIMEOUT_S)
        for k in range(500):  # let the recorder's time source see /clock first
            tick(k)
            time.sleep(1e-3)
        next_t = time.monotonic()
        for k in range(500, 500 + n):
            tick(k)
            state_pub.publish(state_msg(k))
            next_t += 1e-3
            time.sleep(max(0.0, next_t - time.monotonic()))
        wait_for(lambda: status.get(topics.STATE) == str(n), TIMEOUT_S)
    finally:
        rc = stop(proc, signal.SIGINT)
    assert rc == 0, read_log(tmp_path)
    from hydro_ftc.bag.reader import read_messages
    times = [m.log_time_ns for m in read_messages(bag, topics=[topics.STATE])]
    assert len(times) == n
    assert sim_start_ns <= times[0] and times[-1] <= sim_start_ns + (500 + n + 100) * 1_000_000
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['custom_data']['use_sim_time'] == 'true'
