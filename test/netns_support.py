"""A network namespace + veth pair of private addresses, a DDS peer inside it, and the UDP
sockets of a process - for the confinement tests (test_graph_confinement.py, docs/security.md).

Only loopback and the veth pair created here carry traffic; :meth:`NetNs.close` removes both.
"""
import json
import os
import random
import shutil
import socket
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

PEER_SCRIPT = textwrap.dedent('''
    import json, sys, time
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rcl_interfaces.srv import SetParameters

    target, name, value, wait_s = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
    rclpy.init()
    node = Node('netns_peer')
    client = node.create_client(SetParameters, target + '/set_parameters')
    seen, result = set(), None
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
        seen |= {ns.rstrip('/') + '/' + n for n, ns in node.get_node_names_and_namespaces()}
        if result is None and client.service_is_ready():
            req = SetParameters.Request()
            req.parameters = [Parameter(name, value=value).to_parameter_msg()]
            fut = client.call_async(req)
            rclpy.spin_until_future_complete(node, fut, timeout_sec=3.0)
            res = fut.result()
            result = bool(res.results[0].successful) if res is not None else 'timeout'
        if result is True and target in seen:
            break
    seen.discard('/netns_peer')
    print('PEER ' + json.dumps({'seen': sorted(seen), 'set': result}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
''')


class NetNsUnavailable(Exception):
    """ip netns / veth cannot be used here (not root, no iproute2, no permission)."""


def _ip(*args, check=True):
    res = subprocess.run(['ip', *args], capture_output=True, text=True, timeout=20)
    if check and res.returncode != 0:
        raise NetNsUnavailable(f'ip {" ".join(args)}: {res.stderr.strip() or res.returncode}')
    return res


def _used_10_213_subnets():
    res = _ip('-4', '-o', 'addr', 'show', check=False)
    used = set()
    for line in res.stdout.splitlines():
        for word in line.split():
            if word.startswith('10.213.'):
                used.add(int(word.split('.')[2]))
    return used


class NetNs:
    """``ip netns add`` + a veth pair: host side ``host_addr``/30, namespace side
    ``peer_addr``/30, both up, plus lo up inside the namespace."""

    def __init__(self):
        if shutil.which('ip') is None:
            raise NetNsUnavailable('iproute2 (ip) is not installed')
        if os.geteuid() != 0:
            raise NetNsUnavailable('creating a network namespace needs root')
        tag = f'{os.getpid() % 10000:04d}{random.randrange(16 ** 3):03x}'
        self.name = f'hftc-{tag}'
        self.host_if, self.peer_if = f'hfh{tag}', f'hfp{tag}'
        free = sorted(set(range(256)) - _used_10_213_subnets())
        net = random.choice(free)
        quad = random.randrange(64) * 4
        self.host_addr, self.peer_addr = f'10.213.{net}.{quad + 1}', f'10.213.{net}.{quad + 2}'
        self._created = []
        try:
            _ip('netns', 'add', self.name)
            self._created.append('ns')
            _ip('link', 'add', self.host_if, 'type', 'veth', 'peer', 'name', self.peer_if)
            self._created.append('veth')
            _ip('link', 'set', self.peer_if, 'netns', self.name)
            _ip('addr', 'add', f'{self.host_addr}/30', 'dev', self.host_if)
            _ip('link', 'set', self.host_if, 'up')
            self.exec_ip('addr', 'add', f'{self.peer_addr}/30', 'dev', self.peer_if)
            self.exec_ip('link', 'set', self.peer_if, 'up')
            self.exec_ip('link', 'set', 'lo', 'up')
        except NetNsUnavailable:
            self.close()
            raise
        except Exception:
            self.close()
            raise

    def exec_ip(self, *args):
        return _ip('netns', 'exec', self.name, 'ip', *args)

    def reachable(self):
        """A UDP datagram from the namespace reaches the host side (the setup works)."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((self.host_addr, 0))
        sock.settimeout(5)
        port = sock.getsockname()[1]
        code = (f'import socket; s=socket.socket(socket.AF_INET, socket.SOCK_DGRAM); '
                f's.sendto(b"ping", ("{self.host_addr}", {port}))')
        try:
            subprocess.run(['ip', 'netns', 'exec', self.name, sys.executable, '-c', code],
                           check=True, timeout=20, capture_output=True)
            data, addr = sock.recvfrom(16)
            return data == b'ping' and addr[0] == self.peer_addr
        except (OSError, subprocess.SubprocessError):
            return False
        finally:
            sock.close()

    def run_peer(self, domain_id, target='/plant', name='fault.ct', value=4.5e-7, wait_s=8.0):
        """A plain rclpy participant in the namespace (ROS_STATIC_PEERS = host side, range
        SUBNET, no hydro_ftc settings) lists nodes and tries to set ``target``'s ``name`` for
        up to ``wait_s``; returns ``{'seen': [...], 'set': True|False|None|'timeout'}``."""
        env = {k: v for k, v in os.environ.items()
               if not k.startswith(('ROS_', 'FASTRTPS_', 'FASTDDS_', 'HYDRO_FTC_'))}
        env.update(ROS_DOMAIN_ID=str(domain_id), ROS_STATIC_PEERS=self.host_addr,
                   ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', PYTHONUNBUFFERED='1')
        res = subprocess.run(
            ['ip', 'netns', 'exec', self.name, sys.executable, '-c', PEER_SCRIPT,
             target, name, repr(value), str(wait_s)],
            env=env, capture_output=True, text=True, timeout=wait_s + 60)
        for line in res.stdout.splitlines():
            if line.startswith('PEER '):
                return json.loads(line[5:])
        raise AssertionError(f'peer failed (rc {res.returncode}): {res.stdout}{res.stderr}')

    def close(self):
        if 'veth' in self._created:
            _ip('link', 'del', self.host_if, check=False)  # also removes the peer end
        if 'ns' in self._created:
            _ip('netns', 'del', self.name, check=False)
        self._created = []


def _hex_addr(text):
    """'0100007F:1F90' (/proc/net/udp, IPv4) -> ('127.0.0.1', 8080)."""
    host, port = text.split(':')
    return socket.inet_ntoa(struct.pack('<I', int(host, 16))), int(port, 16)


def udp_sockets(pid):
    """[(address, port)] of the IPv4 UDP sockets process ``pid`` holds (/proc, no ss needed);
    IPv6 UDP sockets are listed with address 'ipv6:<hex>'."""
    inodes = set()
    fd_dir = Path(f'/proc/{pid}/fd')
    for fd in fd_dir.iterdir():
        try:
            link = os.readlink(fd)
        except OSError:
            continue
        if link.startswith('socket:['):
            inodes.add(link[8:-1])
    out = []
    for table, v6 in (('/proc/net/udp', False), ('/proc/net/udp6', True)):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if len(f) > 9 and f[9] in inodes:
                if v6:
                    out.append(('ipv6:' + f[1].split(':')[0], int(f[1].split(':')[1], 16)))
                else:
                    out.append(_hex_addr(f[1]))
    return sorted(out)
