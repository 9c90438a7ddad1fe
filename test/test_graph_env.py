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
