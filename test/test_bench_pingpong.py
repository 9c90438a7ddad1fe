"""benchmarks/rclpy_pingpong.py: the floor benchmark ends with a message when its other side
never comes, instead of spinning for ever (a ping busy-looped once when its pong had died)."""
import subprocess
import sys


from hydro_ftc.graph_env import allocate_domain, graph_environment

from graph_support import ROOT


def test_a_ping_without_its_pong_gives_up_with_a_message():
    lease = allocate_domain()
    try:
        proc = subprocess.run(
            [sys.executable, str(ROOT / 'benchmarks' / 'rclpy_pingpong.py'), '--role', 'ping',
             '--round-trips', '10', '--startup-deadline-s', '2'],
            env=graph_environment(lease=lease), cwd=ROOT, capture_output=True, text=True,
            timeout=120)
    finally:
        lease.release()
    assert proc.returncode == 1, proc.stderr
    assert 'ping: no message from the other side' in proc.stderr
    assert 'before the start' in proc.stderr
    assert proc.stdout == ''
