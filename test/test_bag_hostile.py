"""Hostile and damaged bag files (issue 14, items 6, 8, 11): every tool that opens a bag
(analyze, replay, bag info, bag repair) names the file and what is wrong and exits with 2,
never follows a path out of the bag directory, and never shows a library traceback."""
import os
import shutil

import pytest
import yaml

from analysis_helpers import write_run
from hydro_ftc.analysis import analyze
from hydro_ftc.app import replay
from hydro_ftc.analysis.trace_from_bag import load_run
from hydro_ftc.bag import repair
from hydro_ftc.core.params import load_scenario, with_overrides
from hydro_ftc.core.simulator import simulate


@pytest.fixture(scope='module')
def sim(scenarios_dir):
    scen = with_overrides(load_scenario(scenarios_dir / 'case1.yaml'),
                          {'sim.duration_s': 2.0, 'fault.t_f_s': 1.0,
                           'design.controller': 'nrc'})
    trace, _ = simulate(scen)
    return scen, trace


@pytest.fixture
def run_dir(sim, tmp_path):
    scen, trace = sim
    write_run(tmp_path / 'run', scen, trace)
    return tmp_path / 'run'


def _metadata(bag):
    return yaml.safe_load((bag / 'metadata.yaml').read_text())


def _tools(bag, tmp_path):
    """Exit codes of every tool that opens ``bag``."""
    return {
        'analyze': analyze.main([str(bag), '--no-plots', '--out', str(tmp_path / 'a')]),
        'replay': replay.main([str(bag), '--set', 'detector.persistence_s=0.01']),
        'info': repair.info_main([str(bag)]),
        'repair': repair.repair_main([str(bag)]),
    }


def test_a_path_out_of_the_bag_is_refused_by_every_tool(run_dir, tmp_path, capsys):
    bag = run_dir / 'bag'
    victim = tmp_path / 'victim'
    victim.mkdir()
    (victim / 'important.mcap').write_bytes((bag / 'bag_0.mcap').read_bytes())
    before = (victim / 'important.mcap').read_bytes()
    meta = _metadata(bag)
    meta['rosbag2_bagfile_information']['relative_file_paths'] = ['../../victim/important.mcap']
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    os.unlink(bag / 'bag_0.mcap')
    codes = _tools(bag, tmp_path)
    err = capsys.readouterr().err
    assert codes == {'analyze': 2, 'replay': 2, 'info': 2, 'repair': 2}, err
    assert sorted(os.listdir(victim)) == ['important.mcap']     # not renamed, no .truncated
    assert (victim / 'important.mcap').read_bytes() == before   # not rewritten
    assert err.count('outside the bag directory') == 4 and 'Traceback' not in err


def test_a_symlink_out_of_the_bag_is_refused(run_dir, tmp_path, capsys):
    bag = run_dir / 'bag'
    outside = tmp_path / 'elsewhere.mcap'
    shutil.move(bag / 'bag_0.mcap', outside)
    os.symlink(outside, bag / 'bag_0.mcap')
    assert analyze.main([str(bag), '--no-plots', '--out', str(tmp_path / 'a')]) == 2
    assert 'outside the bag directory' in capsys.readouterr().err


def test_a_zeroed_block_inside_a_chunk_is_named_not_a_zstd_traceback(run_dir, tmp_path, capsys):
    bag = run_dir / 'bag'
    mcap = bag / 'bag_0.mcap'
    data = bytearray(mcap.read_bytes())
    assert len(data) > 200_000
    start = len(data) // 3
    data[start:start + 65536] = bytes(65536)
    mcap.write_bytes(bytes(data))
    assert analyze.main([str(bag), '--no-plots', '--out', str(tmp_path / 'a')]) == 2
    assert replay.main([str(bag), '--set', 'detector.persistence_s=0.01']) == 2
    err = capsys.readouterr().err
    assert err.count(f'{mcap}: chunk at byte') == 2, err
    assert 'damaged' in err and 'ZstdError' not in err.split('damaged')[0]


@pytest.mark.parametrize('text, what', [
    ('rosbag2_bagfile_information: {version: 9\n  duration: [', 'not valid YAML'),
    ('&x [1, *x]\n', 'YAML aliases and merge keys are not allowed'),
    ('- &x [1]\n- *x\n', 'YAML aliases and merge keys are not allowed'),
    ('rosbag2_bagfile_information: [1, 2]\n', 'must be a mapping'),
])
def test_malformed_metadata_is_named_by_every_tool(run_dir, tmp_path, capsys, text, what):
    bag = run_dir / 'bag'
    (bag / 'metadata.yaml').write_text(text)
    codes = _tools(bag, tmp_path)
    err = capsys.readouterr().err
    assert codes == {'analyze': 2, 'replay': 2, 'info': 2, 'repair': 2}, err
    assert err.count(str(bag / 'metadata.yaml')) >= 4 and err.count(what) >= 4, err
    assert 'Traceback' not in err


@pytest.mark.parametrize('count', [10 ** 12, -5, 'lots', True])
def test_bag_info_validates_the_message_count(run_dir, capsys, count):
    bag = run_dir / 'bag'
    meta = _metadata(bag)
    meta['rosbag2_bagfile_information']['message_count'] = count
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    assert repair.info_main([str(bag)]) == 2
    out = capsys.readouterr()
    assert 'message_count' in out.err and str(count) not in out.out


def test_bag_info_checks_the_count_against_the_mcap(run_dir, capsys):
    bag = run_dir / 'bag'
    meta = _metadata(bag)
    info = meta['rosbag2_bagfile_information']
    info['message_count'] += 7
    info['topics_with_message_count'][0]['message_count'] += 7   # consistent, but a lie
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    assert repair.info_main([str(bag)]) == 2
    assert 'the .mcap file(s) hold' in capsys.readouterr().err
    assert repair.repair_main([str(bag)]) == 0                   # repair fixes it
    assert repair.info_main([str(bag)]) == 0


def test_a_bag_repaired_elsewhere_keeps_its_parameters(sim, run_dir, tmp_path):
    scen, _ = sim
    fixed = tmp_path / 'fixed'
    assert repair.repair_main([str(run_dir / 'bag'), '--out', str(fixed)]) == 0
    run = load_run(fixed, plot_points=None)
    assert run.params_path is not None
    assert run.scenario.flat() == scen.flat()
    assert run.metrics()['controller'] == 'nrc'
    assert not [w for w in run.warnings if 'defaults' in w]


def test_an_unclosed_bag_is_analysed_up_to_its_damage_and_says_so(run_dir):
    """A recorder killed mid-run (no metadata.yaml, no index, a partial last chunk): the
    analysis reads the complete chunks and warns that the file was not closed."""
    bag = run_dir / 'bag'
    mcap = bag / 'bag_0.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(data[:int(len(data) * 0.6)])
    os.unlink(bag / 'metadata.yaml')
    run = load_run(bag, plot_points=None)
    note = [w for w in run.warnings if w.startswith(f'{mcap}: not closed properly')]
    assert note and 'hydro-ftc bag repair' in note[0], run.warnings
    assert 0 < run.metrics()['samples'] < 2000


def test_an_alias_in_a_channels_qos_string_is_named_not_expanded(tmp_path, capsys):
    """The QoS string of an MCAP channel is YAML from the file: bag info and bag repair (which
    read it when no metadata.yaml is left) refuse an alias with exit 2, naming the file and
    the channel (4df4187 expanded it: exit 0)."""
    from mcap.writer import Writer
    bag = tmp_path / 'bag'
    bag.mkdir()
    with open(bag / 'bag_0.mcap', 'wb') as stream:
        writer = Writer(stream)
        writer.start(profile='ros2', library='test')
        schema = writer.register_schema(name='std_msgs/msg/Bool', encoding='ros2msg',
                                        data=b'bool data')
        channel = writer.register_channel(
            topic='/hydro/fault_flag', message_encoding='cdr', schema_id=schema,
            metadata={'offered_qos_profiles': '- &p {depth: 1}\n- *p\n'})
        writer.add_message(channel_id=channel, log_time=1, publish_time=1,
                           data=b'\x00\x01\x00\x00\x01', sequence=0)
        writer.finish()
    assert repair.info_main([str(bag)]) == 2
    assert repair.repair_main([str(bag)]) == 2
    err = capsys.readouterr().err
    assert err.count(f"{bag / 'bag_0.mcap'}: channel '/hydro/fault_flag': offered_qos_profiles: "
                     f"not valid YAML: an alias") == 2, err
    assert not (bag / 'metadata.yaml').exists()
