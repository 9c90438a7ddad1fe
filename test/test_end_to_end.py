"""End to end through the real processes: `hydro-ftc run` (lockstep, recorder on) -> bag ->
`hydro-ftc analyze` / `replay`, against the offline simulator. The bag is also opened with the
independent `rosbags` reader."""
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from hydro_ftc.graph_env import graph_environment
from hydro_ftc.core.params import load_scenario
from hydro_ftc.core.simulator import simulate

from conftest import SCENARIOS


HYDRO = [sys.executable, '-m', 'hydro_ftc.app.cli']
OVERRIDES = {'fault.t_f_s': 1.0, 'sim.duration_s': 2.0}
PER_SAMPLE_TOPICS = ('/hydro/state', '/hydro/command', '/hydro/detector_status',
                     '/hydro/residual')


def _scenario_file(tmp_path):
    doc = yaml.safe_load((SCENARIOS / 'case1.yaml').read_text())
    params = doc['/**']['ros__parameters']
    params['fault']['t_f_s'] = OVERRIDES['fault.t_f_s']
    params['sim']['duration_s'] = OVERRIDES['sim.duration_s']
    path = tmp_path / 'case1_short.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.fixture(scope='module')
def recorded_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('e2e')
    scen = _scenario_file(tmp)
    out = tmp / 'run'
    env = graph_environment()
    res = subprocess.run(HYDRO + ['run', str(scen), '--out', str(out), '--quiet'], env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    return scen, out


@pytest.fixture(scope='module')
def offline(recorded_run):
    scen, _ = recorded_run
    return simulate(load_scenario(scen))


def test_bag_is_a_rosbag2_directory_with_every_sample(recorded_run, offline):
    _, out = recorded_run
    bag = out / 'bag'
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    n = offline[1]['samples']
    for topic in PER_SAMPLE_TOPICS:
        assert counts[topic] == n, (topic, counts)
    # the latched flag: once at the first sample, then at every transition of I_m
    i_m = offline[0]['i_m'] > 0.5
    assert counts['/hydro/fault_flag'] == 1 + int((i_m[1:] != i_m[:-1]).sum()), counts


def test_independent_reader_decodes_the_bag(recorded_run, offline):
    from rosbags.highlevel import AnyReader
    _, out = recorded_run
    trace = offline[0]
    with AnyReader([out / 'bag']) as reader:
        conns = [c for c in reader.connections if c.topic == '/hydro/state']
        ks = []
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            assert msg.layout.dim[-1].label.startswith('sample,t_s,y_m')
            ks.append(msg.data[0])
            k = int(msg.data[0])
            assert msg.data[2] == trace['y_m'][k]  # bit-identical to the offline simulator
        assert ks == sorted(ks) and len(ks) == len(trace['t_s'])


def test_analyze_of_the_bag_equals_the_offline_simulator(recorded_run, offline, tmp_path):
    _, out = recorded_run
    rep = tmp_path / 'report'
    res = subprocess.run(HYDRO + ['analyze', str(out / 'bag'), '--out', str(rep)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    got = json.loads((rep / 'metrics.json').read_text())
    want = offline[1]
    assert want['first_detection_s'] is not None
    for key, value in want.items():
        if key in ('wall_seconds', 'scenario', 'controller'):
            continue
        if isinstance(value, float):
            assert got[key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
        else:
            assert got[key] == value, key
    assert any(p.suffix == '.png' for p in rep.iterdir())
    assert (rep / 'report.html').is_file()


def test_replay_with_longer_persistence_moves_detection_as_simulation_predicts(recorded_run,
                                                                              tmp_path):
    scen, out = recorded_run
    js = tmp_path / 'replay.json'
    res = subprocess.run(HYDRO + ['replay', str(out / 'bag'), '--set',
                                  'detector.persistence_s=0.03', '--json', str(js)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    result = json.loads(js.read_text())
    predicted = simulate(load_scenario(scen, {'detector.persistence_s': 0.03}))[1]
    assert result['replay']['first_detection_s'] == pytest.approx(
        predicted['first_detection_s'], abs=1e-12)
    assert result['replay']['first_detection_s'] > result['recorded']['first_detection_s']


def test_lockstep_batches_hold_100_rows_to_spare_the_loop_a_delivery_each_10(recorded_run,
                                                                            offline):
    """Lockstep: /hydro/plant_truth and /hydro/controller_status go to the recorder 100 rows a
    message (record_log.batch_rows; `batch`, 10, in realtime), the rest at the end: every
    sample once, in order."""
    from hydro_ftc.bag.cdr import decode_float64_multi_array, rows
    from hydro_ftc.bag.reader import read_messages
    from hydro_ftc.core import topics
    _, out = recorded_run
    n = offline[1]['samples']
    for topic in (topics.PLANT_TRUTH, topics.CONTROLLER_STATUS):
        sizes, samples = [], []
        for m in read_messages(out / 'bag', [topic]):
            got = rows(decode_float64_multi_array(m.data))[1]
            sizes.append(len(got))
            samples += [int(r[0]) for r in got]
        assert samples == list(range(n)), topic
        assert sizes == [100] * (n // 100) + ([n % 100] if n % 100 else []), (topic, sizes)


def test_bag_log_times_are_the_simulated_sample_times(recorded_run, offline):
    """Lockstep: every per-sample record is logged at its own t_k (the recorder dates it from
    its data), although the plant publishes /clock only every `batch` samples (issue 15: one
    DDS delivery less per sample): /clock holds only t_k of every `batch`-th sample and t_n."""
    from hydro_ftc.bag.cdr import RawCodec, decode_clock
    from hydro_ftc.bag.reader import read_messages
    from hydro_ftc.core import topics
    from hydro_ftc.core.params import NODE_DEFAULTS
    scen, out = recorded_run
    n = offline[1]['samples']
    T = load_scenario(scen).sim.control_period_s
    codecs = {r.topic: RawCodec(r.fields) for r in topics.RECORDS if not r.batched}
    clocks, dated = [], {t: 0 for t in codecs}
    for m in read_messages(out / 'bag', list(codecs) + [topics.CLOCK]):
        if m.topic == topics.CLOCK:
            clocks.append(decode_clock(m.data).ns)
            continue
        k, t_s = codecs[m.topic].decode(m.data)[:2]
        assert m.log_time_ns == round(t_s * 1e9), (m.topic, k)
        dated[m.topic] += 1
    assert dated == {t: n for t in codecs}
    batch = NODE_DEFAULTS['batch']
    want = [round(k * T * 1e9) for k in range(0, n, batch)] + [round(n * T * 1e9)]
    # /clock is best effort (rclpy TimeSource QoS): a copy may be lost, never one too many
    assert set(clocks) <= set(want) and clocks == sorted(clocks), clocks[:20]
    assert len(clocks) >= len(want) - 2, (len(clocks), len(want))


def test_the_fault_flag_is_dated_within_a_clock_period_of_its_sample(recorded_run):
    """The recorder dates a message without a time of its own (the latched fault flag) by the
    latest simulated time it recorded, i.e. the last /clock (every `batch` samples), and
    `analyze` counts false alarms from those dates: the flag's rise is logged no more than one
    /clock period before the detector status whose I_m rose (here at 1.020 s, a multiple of
    `batch`: the /clock of that sample or, lost or late - best effort -, the one before).
    /clock every 100 samples, like the batches, logged this rise at 1.000 s and Case 2's at
    6.600 s for 6.631 s."""
    import numpy as np

    from hydro_ftc.bag.cdr import RawCodec
    from hydro_ftc.bag.reader import read_messages
    from hydro_ftc.core import topics
    from hydro_ftc.core.params import NODE_DEFAULTS
    scen, out = recorded_run
    T = load_scenario(scen).sim.control_period_s
    codec = RawCodec(topics.DETECTOR_STATUS_FIELDS)
    i = topics.DETECTOR_STATUS_RECORD.index('i_m')
    status = [codec.decode(m.data) for m in read_messages(out / 'bag', [topics.DETECTOR_STATUS])]
    i_m = np.array([s[i] for s in status]) > 0.5
    rises = [status[k][1] for k in range(1, len(status)) if i_m[k] and not i_m[k - 1]]
    flags = [m.log_time_ns * 1e-9 for m in read_messages(out / 'bag', [topics.FAULT_FLAG])
             if m.data[4] == 1]   # std_msgs/Bool True after the 4-byte CDR header
    assert rises and len(flags) == len(rises), (rises, flags)
    for t_rise, t_flag in zip(rises, flags):
        assert -1e-9 <= t_rise - t_flag <= NODE_DEFAULTS['batch'] * T + 1e-9, (t_rise, t_flag)


def test_recorder_takes_the_per_sample_records_from_their_batched_logs(recorded_run):
    """Lockstep: the recorder subscribes the batched log copies (/hydro/log/*, one delivery per
    `batch` samples) instead of state, command and detector status (one per sample each), and
    writes their rows back as the records' own messages: the bag has the record topics, full
    (test_bag_is_a_rosbag2_directory_with_every_sample), and no log topic."""
    from hydro_ftc.core import topics
    _, out = recorded_run
    # the log of the process hosting the recorder (lockstep: its own, recorder.log, by default)
    log = Path(json.loads((out / 'run.json').read_text())['nodes']['recorder']['log']).read_text()
    for log_topic, record in topics.LOG_TOPICS.items():
        assert f'recording {record.topic} [std_msgs/msg/Float64MultiArray] from its batched ' \
               f'log {log_topic}' in log, log
    meta = yaml.safe_load((out / 'bag' / 'metadata.yaml').read_text())
    names = {t['topic_metadata']['name']
             for t in meta['rosbag2_bagfile_information']['topics_with_message_count']}
    assert not names & set(topics.LOG_TOPICS), names
    assert set(topics.LOG_TOPIC_OF) <= names


def test_residual_is_written_from_the_detector_status_log(recorded_run):
    """Lockstep: r (46) is a column of the detector status rows, so the recorder writes
    /hydro/residual from the status log (0 deliveries per sample to it): one std_msgs/Float64
    per sample, the detector's own bytes of the same value, dated its t_k."""
    from hydro_ftc.bag.cdr import RawCodec, encode_float64
    from hydro_ftc.bag.reader import read_messages
    from hydro_ftc.core import topics
    _, out = recorded_run
    log = Path(json.loads((out / 'run.json').read_text())['nodes']['recorder']['log']).read_text()
    assert (f'recording {topics.RESIDUAL} [std_msgs/msg/Float64] from the residual column of '
            f'/hydro/log/detector_status') in log, log
    codec = RawCodec(topics.DETECTOR_STATUS_FIELDS)
    i = topics.DETECTOR_STATUS_RECORD.index('residual')
    status, residual = {}, {}
    for m in read_messages(out / 'bag', [topics.DETECTOR_STATUS, topics.RESIDUAL]):
        if m.topic == topics.DETECTOR_STATUS:
            row = codec.decode(m.data)
            status[m.log_time_ns] = encode_float64(row[i])
        else:
            assert m.log_time_ns not in residual, m.log_time_ns
            residual[m.log_time_ns] = bytes(m.data)
    assert residual == status


def test_the_composed_loop_sends_no_per_sample_topic_to_dds_without_an_outside_reader(
        recorded_run, offline):
    """Lockstep's default layout (the loop composed, intra-process delivery on) with the
    recorder, which takes the per-sample records from their logs, and nobody else: state,
    command and detector status go from node to node in the process, none to DDS (the
    counters of each node's summary in run.json), while the bag equals the simulator
    (test_analyze_of_the_bag_equals_the_offline_simulator). A record the recorder happened to
    subscribe directly (it discovered the topic before its log) goes to DDS for it, every
    sample, and its hosted readers take it from there."""
    from hydro_ftc.core import topics
    _, out = recorded_run
    run = json.loads((out / 'run.json').read_text())
    n = offline[1]['samples']
    assert run['layout'] == 'loop' and run['use_intra_process_comms'] is True
    log = Path(run['nodes']['recorder']['log']).read_text()
    plant = run['plant_summary']['intra_process']
    ctl = run['node_summaries']['controller']['intra_process']
    det = run['node_summaries']['detector']['intra_process']
    for topic, pub, readers in ((topics.STATE, plant, (ctl, det)), (topics.COMMAND, ctl, (plant,)),
                                (topics.DETECTOR_STATUS, det, (ctl,))):
        direct = f'recording {topic} [std_msgs/msg/Float64MultiArray] reliable' in log
        assert pub[topic] == {'published': n, 'sent_to_dds': n if direct else 0}, \
            (topic, direct, pub[topic])
        for reader in readers:
            assert reader[topic] == ({'delivered': 0, 'from_dds': n} if direct else
                                     {'delivered': n, 'from_dds': 0}), (topic, reader[topic])
