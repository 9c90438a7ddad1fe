"""graph_env: the DDS scope settings (no DDS started) and the checked domain id allocation."""
import multiprocessing
import os
import subprocess
import sys
import threading

import pytest

from hydro_ftc import graph_env as ge


@pytest.fixture(autouse=True)
def no_session_domain(monkeypatch):
    """Without the session's ROS_DOMAIN_ID (conftest.py exports the id it reserved): the
    allocator always skips the user's id, so with the session's among a test's fixed
    candidates (7, 9, 11, 1-3: ~1 run in 20) that test saw a free id as taken."""
    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)


# ------------------------------------------------------------------------- DDS scope

def test_default_scope_is_loopback_profile():
    s = ge.confinement_settings({}, cwd='/')
    assert s.mode == 'loopback' and s.confined
    assert s.env[ge.PROFILE_VAR] == str(ge.LOOPBACK_PROFILE)
    assert s.env[ge.RANGE_VAR] == 'SYSTEM_DEFAULT'
    assert ge.LOOPBACK_PROFILE.is_file()
    text = ge.LOOPBACK_PROFILE.read_text()
    assert '<useBuiltinTransports>false</useBuiltinTransports>' in text
    assert '<address>127.0.0.1</address>' in text and '<type>SHM</type>' in text


@pytest.mark.parametrize('rng', ['LOCALHOST', 'SUBNET', 'SYSTEM_DEFAULT'])
def test_any_range_becomes_system_default_with_profile(rng):
    s = ge.confinement_settings({ge.RANGE_VAR: rng}, cwd='/')
    assert s.mode == 'loopback' and s.env[ge.RANGE_VAR] == 'SYSTEM_DEFAULT'
    assert bool(s.notes) == (rng == 'SUBNET')


def test_off_range_is_kept():
    s = ge.confinement_settings({ge.RANGE_VAR: 'OFF'}, cwd='/')
    assert s.mode == 'off' and s.env == {}


@pytest.mark.parametrize('var', ge.USER_PROFILE_VARS)
def test_user_profile_is_respected(var, tmp_path):
    s = ge.confinement_settings({var: '/etc/my.xml'}, cwd=str(tmp_path))
    assert s.mode == 'user-profile' and not s.confined
    assert s.env == {ge.RANGE_VAR: 'LOCALHOST'} and '/etc/my.xml' in s.notes[0]


def test_default_profile_file_in_cwd_is_a_user_profile(tmp_path):
    (tmp_path / 'DEFAULT_FASTRTPS_PROFILES.xml').write_text('<profiles/>')
    assert ge.confinement_settings({}, cwd=str(tmp_path)).mode == 'user-profile'
    assert ge.confinement_settings({'SKIP_DEFAULT_XML_FILE': '1'},
                                   cwd=str(tmp_path)).mode == 'loopback'


def test_inherited_profile_is_ours_not_the_users():
    child = ge.graph_environment(base={}, domain_id=5)
    s = ge.confinement_settings(child, cwd='/')
    assert s.mode == 'loopback' and not s.notes
    assert child['ROS_DOMAIN_ID'] == '5' and child[ge.NOTED_VAR] == '1'


def test_network_opt_in_leaves_defaults_and_undoes_inherited():
    assert ge.confinement_settings({ge.SCOPE_VAR: 'network'}).env == {}
    child = ge.graph_environment(base={}, domain_id=5)
    child[ge.SCOPE_VAR] = 'network'
    out = ge.graph_environment(base=child)
    assert ge.PROFILE_VAR not in out and ge.RANGE_VAR not in out
    assert ge.confinement_settings({ge.SCOPE_VAR: 'bogus'}, cwd='/').mode == 'loopback'


def test_other_rmw_gets_localhost_only():
    s = ge.confinement_settings({'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'})
    assert s.mode == 'other-rmw' and s.env == {ge.RANGE_VAR: 'LOCALHOST'}


def test_user_domain_id_is_kept():
    assert ge.graph_environment(base={'ROS_DOMAIN_ID': '42'})['ROS_DOMAIN_ID'] == '42'


def test_confine_current_process_in_a_fresh_process():
    code = ('import os; from hydro_ftc.graph_env import confine_current_process as c; '
            'r = c(); print(r.mode, os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"], '
            'os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"])')
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(('ROS_AUTOMATIC', 'FASTRTPS_', 'FASTDDS_', 'HYDRO_FTC_'))}
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True,
                         text=True, check=True, cwd='/').stdout.split()
    assert out == ['loopback', str(ge.LOOPBACK_PROFILE), 'SYSTEM_DEFAULT']


def test_user_profile_warns_once(capsys, monkeypatch):
    monkeypatch.setattr(ge, '_noted', set())
    for _ in range(3):
        ge._warn(ge.confinement_settings({ge.PROFILE_VAR: '/x.xml'}).notes, {})
    assert capsys.readouterr().err.count('your Fast DDS profile') == 1


# ------------------------------------------------------------------------- domain ids

def _hold(lock_dir, queue, release):
    lease = ge.allocate_domain(lock_dir, check_ports=False)
    queue.put(lease.domain_id)
    release.wait(30)
    lease.release()


def test_ten_concurrent_processes_get_distinct_ids(tmp_path):
    ctx = multiprocessing.get_context('spawn')
    queue, release = ctx.Queue(), ctx.Event()
    procs = [ctx.Process(target=_hold, args=(str(tmp_path), queue, release)) for _ in range(10)]
    for p in procs:
        p.start()
    try:
        ids = [queue.get(timeout=60) for _ in procs]
    finally:
        release.set()
        for p in procs:
            p.join(30)
    assert len(set(ids)) == 10 and all(1 <= i <= 101 for i in ids), ids
    assert all(p.exitcode == 0 for p in procs)


def test_ten_concurrent_threads_get_distinct_ids(tmp_path):
    leases, barrier = [], threading.Barrier(10)

    def grab():
        barrier.wait()
        leases.append(ge.allocate_domain(tmp_path, candidates=range(1, 13), check_ports=False))

    threads = [threading.Thread(target=grab) for _ in range(10)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    try:
        assert len({lease.domain_id for lease in leases}) == 10
    finally:
        for lease in leases:
            lease.release()


def test_all_taken_raises_and_release_frees(tmp_path):
    with ge.allocate_domain(tmp_path, candidates=[7], check_ports=False) as lease:
        assert lease.domain_id == 7 and ge.domain_locked(7, tmp_path)
        with pytest.raises(RuntimeError, match='no free ROS domain id'):
            ge.allocate_domain(tmp_path, candidates=[7], check_ports=False)
    assert not ge.domain_locked(7, tmp_path)
    assert ge.allocate_domain(tmp_path, candidates=[7], check_ports=False).domain_id == 7


def test_lock_of_a_killed_process_is_reusable(tmp_path):
    code = ('import sys, time; from hydro_ftc.graph_env import allocate_domain; '
            'l = allocate_domain(sys.argv[1], candidates=[9], check_ports=False); '
            'print(l.domain_id, flush=True); time.sleep(60)')
    holder = subprocess.Popen([sys.executable, '-c', code, str(tmp_path)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == '9'
        assert ge.domain_locked(9, tmp_path)
        with pytest.raises(RuntimeError):
            ge.allocate_domain(tmp_path, candidates=[9], check_ports=False)
    finally:
        holder.kill()
        holder.wait(10)
    assert (tmp_path / 'domain-9.lock').exists()  # the file stays, the flock is gone
    with ge.allocate_domain(tmp_path, candidates=[9], check_ports=False) as lease:
        assert lease.domain_id == 9


def test_user_domain_and_bound_ports_are_skipped(tmp_path, monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', '3')
    with ge.allocate_domain(tmp_path, candidates=[3, 4], check_ports=False) as lease:
        assert lease.domain_id == 4
    monkeypatch.delenv('ROS_DOMAIN_ID')
    monkeypatch.setattr(ge, 'bound_udp_ports', lambda: {7400 + 250 * 5 + 10})
    with ge.allocate_domain(tmp_path, candidates=[5, 6]) as lease:
        assert lease.domain_id == 6
    assert ge.domain_in_use(5, {7400 + 250 * 5 + 10}) and not ge.domain_in_use(6, set())


def test_lease_fd_is_not_inherited_unless_passed(tmp_path):
    with ge.allocate_domain(tmp_path, candidates=[11], check_ports=False) as lease:
        assert not os.get_inheritable(lease.fd)
        probe = ('import sys; from hydro_ftc.graph_env import domain_locked; '
                 'print(domain_locked(11, sys.argv[1]))')
        # a child that inherited the fd keeps the domain reserved after the parent lets go
        child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(30)'],
                                 pass_fds=[lease.fd])
    try:
        out = subprocess.run([sys.executable, '-c', probe, str(tmp_path)],
                             capture_output=True, text=True, check=True).stdout.strip()
        assert out == 'True'
    finally:
        child.kill()
        child.wait(10)
    assert not ge.domain_locked(11, tmp_path)


def test_lock_dir_is_world_writable_sticky(tmp_path):
    d = ge.lock_dir(tmp_path / 'locks')
    assert d.is_dir() and (d.stat().st_mode & 0o7777) == 0o1777


def test_pick_domain_avoids_locked_ids(tmp_path, monkeypatch):
    monkeypatch.setenv(ge.LOCK_DIR_VAR, str(tmp_path))
    monkeypatch.setattr(ge, 'DOMAIN_IDS', range(1, 4))
    monkeypatch.setattr(ge, 'bound_udp_ports', set)
    with ge.allocate_domain(candidates=[1], check_ports=False), \
            ge.allocate_domain(candidates=[2], check_ports=False):
        assert {ge.pick_domain() for _ in range(20)} == {3}


def test_ids_are_not_taken_again_before_every_other_was(tmp_path):
    """12 leases taken and released one after the other over 12 candidates: 12 distinct ids
    (least recently taken first; random order alone repeats one with near certainty,
    1 - 12!/12^12), and the 13th is the first one again."""
    ids = []
    for _ in range(13):
        with ge.allocate_domain(tmp_path, candidates=range(1, 13), check_ports=False) as lease:
            ids.append(lease.domain_id)
    assert sorted(ids[:12]) == list(range(1, 13)), ids
    assert ids[12] == ids[0], ids


def test_least_recently_used_first_order():
    order = ge.least_recently_used_first(range(1, 7), {1: 30.0, 2: 10.0, 3: 20.0})
    assert set(order[:3]) == {4, 5, 6} and order[3:] == [2, 3, 1]


# -------------------------------------------------------------- shared-memory leftovers

def test_stale_shm_files_rule():
    """Fast DDS's `shm clean` rule: a segment or port none of whose lock files is held goes
    with its lock files (and a port's mutex); anything held, unlocked-but-lockless or not
    Fast DDS's stays."""
    names = ['fastrtps_0123456789abcdef', 'fastrtps_0123456789abcdef_el',  # dead
             'fastrtps_fedcba9876543210', 'fastrtps_fedcba9876543210_el',  # alive
             'fastrtps_port7411', 'fastrtps_port7411_el', 'sem.fastrtps_port7411_mutex',  # dead
             'fastrtps_port7413', 'fastrtps_port7413_el', 'fastrtps_port7413_sl',  # one held
             'sem.fastrtps_port7413_mutex',
             'fastrtps_port7001', 'sem.fastrtps_port7001_mutex',  # no lock file: unknown
             'fastrtps_aaaaaaaaaaaaaaaa_el',  # lock file of a segment already gone
             'lttng-ust-wait-6', 'other_el']
    held = {'fastrtps_fedcba9876543210_el', 'fastrtps_port7413_sl'}
    stale = ge.stale_shm_files(names, held.__contains__)
    assert sorted(stale) == sorted([
        'fastrtps_0123456789abcdef', 'fastrtps_0123456789abcdef_el',
        'fastrtps_port7411', 'fastrtps_port7411_el', 'sem.fastrtps_port7411_mutex',
        'fastrtps_aaaaaaaaaaaaaaaa_el'])


def test_clean_stale_shm_keeps_what_a_process_holds_and_young_files(tmp_path):
    import fcntl

    def segment(name, age_s):
        for f in (name, name + '_el'):
            (tmp_path / f).write_bytes(b'x')
            t = os.stat(tmp_path / f).st_mtime - age_s
            os.utime(tmp_path / f, (t, t))
    segment('fastrtps_00000000000000d1', 60)  # dead
    segment('fastrtps_00000000000000a1', 60)  # held below
    segment('fastrtps_00000000000000e1', 0)   # just created: its creator may lock it next
    with open(tmp_path / 'fastrtps_00000000000000a1_el', 'rb') as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a live participant holds it
        removed = ge.clean_stale_shm(str(tmp_path), min_age_s=5.0)
    assert sorted(removed) == ['fastrtps_00000000000000d1', 'fastrtps_00000000000000d1_el']
    assert sorted(os.listdir(tmp_path)) == [
        'fastrtps_00000000000000a1', 'fastrtps_00000000000000a1_el',
        'fastrtps_00000000000000e1', 'fastrtps_00000000000000e1_el']


@pytest.mark.graph
def test_clean_stale_shm_removes_a_killed_participants_files_only(tmp_path):
    """Two real participants (Fast DDS 2.14 through rclpy, the project's profile): the files
    of the SIGKILLed one are stale, those of the one still running are not."""
    import signal
    import time
    code = ('import rclpy, sys, time; rclpy.init(); n = rclpy.create_node("shm_" + sys.argv[1]); '
            'print("up", flush=True); time.sleep(60)')
    env = ge.graph_environment(base=dict(os.environ, ROS_DOMAIN_ID=str(ge.pick_domain())))
    before = set(os.listdir(ge.SHM_DIR))
    procs = [subprocess.Popen([sys.executable, '-c', code, name], env=env,
                              stdout=subprocess.PIPE, text=True) for name in ('a', 'b')]
    try:
        for p in procs:
            assert p.stdout.readline().strip() == 'up'
        files = {}
        for p in procs:
            maps = open(f'/proc/{p.pid}/maps').read()
            files[p.pid] = {os.path.basename(line.split()[-1]) for line in maps.splitlines()
                            if '/dev/shm/fastrtps_' in line}
            assert files[p.pid], 'no Fast DDS segment mapped'
        procs[0].send_signal(signal.SIGKILL)
        procs[0].wait()
        time.sleep(0.2)
        names = set(os.listdir(ge.SHM_DIR))
        stale = set(ge.stale_shm_files(names - before, lambda lock: ge.shm_lock_held(
            os.path.join(ge.SHM_DIR, lock))))
        killed = files[procs[0].pid]
        assert killed <= stale and {f + '_el' for f in killed} <= stale, (killed, stale)
        assert not stale & files[procs[1].pid], stale
    finally:
        for p in procs:
            p.kill()
            p.wait()
        ge.clean_stale_shm()


def test_profile_gives_every_writer_a_heartbeat_well_inside_the_nodes_ack_wait():
    """A reliable sample lost on loopback is repaired only after a writer HEARTBEAT (Fast DDS
    default period 3 s); the nodes wait 2 s for their acknowledgements at the end of a run, so
    the project's default DataWriter profile sends one every 100 ms (docs/notes.md §4
    "Tests"; benchmarks/bench_reliable_repair.py measures the repair)."""
    import xml.etree.ElementTree as ET
    ns = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    root = ET.parse(ge.LOOPBACK_PROFILE).getroot()
    writers = [w for w in root.findall('p:data_writer', ns)
               if w.get('is_default_profile') == 'true']
    assert len(writers) == 1, 'one default data_writer profile'
    period = writers[0].find('p:times/p:heartbeatPeriod', ns)
    assert period is not None
    seconds = (int(period.findtext('p:sec', '0', ns))
               + int(period.findtext('p:nanosec', '0', ns)) * 1e-9)
    assert 0 < seconds <= 0.1


def test_profile_limits_received_datagrams_below_a_stock_fragment():
    """Fast DDS receives a UDP datagram into a buffer of the transport's ``maxMessageSize`` and
    drops a longer one. A stock sender (65500) cuts a sample of more than ~64 kB into datagrams
    of ~65.4 kB: measured, a receive limit of 65300 dropped them and 65450 did not
    (docs/security.md, the oversize bullet). 65000 drops them and lets every datagram of the
    graph itself through (its own senders cut at the same limit); 4 MiB receive buffers hold
    the re-sent bursts beside the graph's own datagrams."""
    import xml.etree.ElementTree as ET
    ns = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    root = ET.parse(ge.LOOPBACK_PROFILE).getroot()
    udp = [t for t in root.findall('p:transport_descriptors/p:transport_descriptor', ns)
           if t.findtext('p:type', '', ns) == 'UDPv4']
    assert len(udp) == 1, 'one UDPv4 transport'
    limit = udp[0].findtext('p:maxMessageSize', None, ns)
    assert limit is not None and 16384 <= int(limit) <= 65000, limit
    # the stock sender re-sends what was dropped: room for its bursts beside the graph's own
    rcvbuf = udp[0].findtext('p:receiveBufferSize', None, ns)
    assert rcvbuf is not None and int(rcvbuf) >= 1 << 22, rcvbuf
