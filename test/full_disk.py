"""A small tmpfs for disk-full tests (root only; tests skip where mounting is not permitted)."""
import contextlib
import subprocess

import pytest


@contextlib.contextmanager
def small_tmpfs(path, size='2m'):
    """Mount a ``size`` tmpfs on ``path`` (created) for the block; skip the test if not allowed."""
    path.mkdir(parents=True, exist_ok=True)
    res = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs', str(path)],
                         capture_output=True, text=True)
    if res.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {res.stderr.strip()}')
    try:
        yield path
    finally:
        subprocess.run(['umount', '-l', str(path)], capture_output=True)
