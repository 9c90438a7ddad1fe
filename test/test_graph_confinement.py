"""Confinement: a participant in another network namespace (veth pair of private addresses,
ROS_STATIC_PEERS = the host side, same ROS_DOMAIN_ID) can neither discover a graph the project
starts nor set a parameter on /plant - however the node is started; with the explicit opt-in
(HYDRO_FTC_DDS_SCOPE=network) the same peer does both (positive control: the setup detects a
leak). docs/security.md. Timeouts only stop a hung test.
"""
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hydro_ftc.app.supervisor import stop_processes
from hydro_ftc.graph_env import allocate_domain
from netns_support import NetNs, NetNsUnavailable, udp_sockets

pytestmark = pytest.mark.slow  # (graph: conftest.py)

ROOT = Path(__file__).resolve().parent.parent
PARAMS = [str(ROOT / 'config' / 'hydro_ftc.yaml'),
          str(ROOT / 'config' / 'scenarios' / 'fault_free.yaml')]


@pytest.fixture(scope='module')
def netns():
    try:
        ns = NetNs()
    except NetNsUnavailable as exc:
        pytest.skip(f'network namespace not available: {exc}')
    try:
        if not ns.reachable():
            pytest.skip(f'veth pair {ns.host_addr} <-> {ns.peer_addr} carries no UDP here')
        yield ns
    finally:
        ns.close()


@pytest.fixture
def domain():
    with allocate_domain() as lease:
        yield lease.domain_id


def plain_env(domain_id, **extra):
    """The environment of a user's shell: no hydro_ftc / DDS settings, only the domain."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(('ROS_', 'FASTRTPS_', 'FASTDDS_', 'HYDRO_FTC_'))}
    env.update(ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED='1', **extra)
    return env


def start_plant(env, tmp_path):
    """The plant node alone as ``ros2 run hydro_ftc plant`` starts it (it waits for the
    controller and detector; its parameter services are up meanwhile)."""
    cmd = [sys.executable, '-m', 'hydro_ftc.ros.plant_node', '--ros-args',
           '--params-file', PARAMS[0], '--params-file', PARAMS[1],
           '-p', 'startup_timeout_s:=120.0', '-p', 'mode:=lockstep']
    log = open(tmp_path / 'plant.log', 'w')
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path)
    proc.log_path = tmp_path / 'plant.log'
    return proc


def wait_sockets(pid, timeout=30.0):
    """The process's UDP sockets once its participant exists (discovery ports bound)."""
    end = time.monotonic() + timeout
    socks = []
    while time.monotonic() < end:
        socks = udp_sockets(pid)
        if len(socks) >= 3:
            time.sleep(0.5)
            return udp_sockets(pid)
        time.sleep(0.2)
    return socks


def stop(proc):
    stop_processes([proc], grace=10.0, group=False)  # SIGINT, SIGTERM, SIGKILL the last resort


def local_set(domain_id, tmp_path):
    """A plain local participant (user's shell, LOCALHOST) can still set the parameter."""
    code = ('import sys; sys.path.insert(0, %r); from netns_support import PEER_SCRIPT; '
            'sys.argv = ["peer", "/plant", "fault.ct", "4.5e-07", "8"]; exec(PEER_SCRIPT)'
            % str(Path(__file__).parent))
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         env=plain_env(domain_id, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'),
                         timeout=60, cwd=tmp_path)
    line = [x for x in res.stdout.splitlines() if x.startswith('PEER ')]
    assert line, res.stdout + res.stderr
    import json
    return json.loads(line[0][5:])


# the node mains call graph_env.confine_current_process() through ros/host.py host; until
# that line is in, this test documents the leak (the plant binds 0.0.0.0) as an expected failure
_RUN_NODE_CONFINES = 'confine_current_process' in (
    ROOT / 'hydro_ftc' / 'ros' / 'host.py').read_text()


@pytest.mark.xfail(not _RUN_NODE_CONFINES, strict=True,
                   reason='ros/host.py host does not call confine_current_process() yet')
def test_ros2_run_plant_is_confined(netns, domain, tmp_path):
    """Started like ``ros2 run`` (nothing in the environment but the domain): every UDP socket
    of the plant is bound to 127.0.0.1 and the peer in the namespace sees no node and cannot
    set fault.ct; a local participant can."""
    plant = start_plant(plain_env(domain), tmp_path)
    try:
        socks = wait_sockets(plant.pid)
        assert socks, plant.log_path.read_text()
        assert all(addr == '127.0.0.1' for addr, _ in socks), socks
        peer = netns.run_peer(domain, wait_s=8.0)
        assert peer['seen'] == [] and peer['set'] is None, peer
        local = local_set(domain, tmp_path)
        assert '/plant' in local['seen'] and local['set'] is True, local
    finally:
        stop(plant)


def test_network_scope_positive_control(netns, domain, tmp_path):
    """The opt-in leaves the DDS defaults: the same peer discovers /plant and sets fault.ct -
    so the negative results above are not an artefact of the namespace setup."""
    plant = start_plant(plain_env(domain, HYDRO_FTC_DDS_SCOPE='network'), tmp_path)
    try:
        socks = wait_sockets(plant.pid)
        assert any(addr != '127.0.0.1' for addr, _ in socks), socks
        peer = netns.run_peer(domain, wait_s=20.0)
        assert '/plant' in peer['seen'] and peer['set'] is True, peer
    finally:
        stop(plant)


def test_hydro_ftc_run_graph_is_confined(netns, domain, tmp_path):
    """A realtime ``hydro-ftc run`` (plant, controller, detector, launcher's watcher): every
    process's sockets on 127.0.0.1, the peer sees none of them and cannot set fault.ct, the
    run ends normally."""
    out = tmp_path / 'run'
    cmd = [sys.executable, '-m', 'hydro_ftc.app.cli', 'run',
           str(ROOT / 'config' / 'scenarios' / 'fault_free.yaml'), '--mode', 'realtime',
           '--set', 'sim.duration_s=10', '--no-record', '--out', str(out)]
    log = open(tmp_path / 'run.log', 'w')
    run = subprocess.Popen(cmd, env=plain_env(domain), stdout=log, stderr=subprocess.STDOUT,
                           cwd=tmp_path)
    try:
        socks = wait_sockets(run.pid)
        time.sleep(2.0)  # the nodes' participants
        pids = [run.pid] + [int(p) for p in subprocess.run(
            ['pgrep', '-P', str(run.pid)], capture_output=True, text=True).stdout.split()]
        per_pid = {pid: udp_sockets(pid) for pid in pids}
        assert len([s for s in per_pid.values() if s]) >= 2, per_pid
        assert all(addr == '127.0.0.1' for s in per_pid.values() for addr, _ in s), per_pid
        peer = netns.run_peer(domain, wait_s=6.0)
        assert peer['seen'] == [] and peer['set'] is None, peer
        assert run.wait(120) == 0, (tmp_path / 'run.log').read_text()
        del socks
    finally:
        stop(run)
