"""A realtime process's own measures (no ROS): SCHED_FIFO, the CPU wake-up latency request, the
GC freeze; ``hydro_ftc.ros.host`` takes them before ``rclpy.init`` (every DDS thread inherits
them), the launcher for a realtime recorder (docs/architecture.md, "Realtime mode"). Also where
a process's teardown watchdog writes (:func:`dump_stream`, :func:`hydro_ftc.ros.spin.teardown`)."""
from __future__ import annotations

import ctypes
import gc
import os
import signal
import struct
import sys
from typing import Any


def dump_stream() -> Any:
    """Where a ``faulthandler`` watchdog writes: ``sys.stderr`` if it has a file descriptor
    (faulthandler writes to the descriptor, without Python), else the process's original
    stderr (``sys.__stderr__``: e.g. under pytest's ``capsys``, whose ``sys.stderr`` has none),
    else None."""
    for stream in (sys.stderr, sys.__stderr__):
        try:
            if stream is not None and stream.fileno() >= 0:
                return stream
        except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation, closed
            continue
    return None


PR_SET_PDEATHSIG = 1
_PRCTL: Any
try:
    _PRCTL = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):  # not Linux
    _PRCTL = None


def die_with_parent(parent_pid: int, sig: int) -> None:
    """This (forked) process gets ``sig`` when its parent dies (Linux ``PR_SET_PDEATHSIG``;
    it survives an ``exec``); if ``parent_pid`` died before the call it kills itself at once.
    Safe in a ``preexec_fn`` (it imports and allocates nothing). Elsewhere than Linux: nothing
    (a killed parent may leave its children)."""
    if _PRCTL is not None:
        _PRCTL(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        if os.getppid() != parent_pid:
            os.kill(os.getpid(), signal.SIGKILL)


def quiet_garbage_collector() -> None:
    """Collect once and freeze everything allocated so far (start-up: rclpy, numpy, the nodes)
    into the permanent generation, so that later full collections only walk objects created
    while running - a full collection of the start-up heap stalled a callback for ms."""
    gc.collect()
    gc.freeze()


def try_sched_fifo(priority: int, name: str | None = None) -> bool:
    """Put this process (and the threads it creates later) under SCHED_FIFO; True if it is.
    Not permitted: unchanged, with a warning naming ``name`` (None: silent, e.g. between a
    fork and its exec)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError, AttributeError) as exc:
        if name is not None:
            print(f'{name}: warning: SCHED_FIFO not permitted ({exc}); continuing with the '
                  'default scheduler', file=sys.stderr)
        return False
    if name is not None:
        print(f'{name}: SCHED_FIFO priority {priority}', file=sys.stderr)
    return True


def hold_cpu_latency(microseconds: int, name: str) -> Any:
    """Request a CPU wake-up latency of ``microseconds`` (PM QoS, ``/dev/cpu_dma_latency``),
    held while the returned file stays open; None, with a warning, when the device cannot be
    opened."""
    try:
        f = open('/dev/cpu_dma_latency', 'wb', buffering=0)
        f.write(struct.pack('i', int(microseconds)))
        print(f'{name}: CPU wake-up latency request {microseconds} us '
              '(/dev/cpu_dma_latency)', file=sys.stderr)
        return f
    except OSError as exc:
        print(f'{name}: warning: no CPU latency request ({exc}); idle CPUs may halt and wake '
              'late', file=sys.stderr)
        return None


def realtime_setup(values: dict[str, dict], label: str) -> Any:
    """SCHED_FIFO and the latency request of the first realtime loop node of ``values``
    ({node: its validated values}; the plant first); the request's file (None: none)."""
    first = next((values[n] for n in sorted(values, key=lambda n: n != 'plant')), None)
    if first is None or first.get('mode') != 'realtime':
        return None
    if first['rt_priority'] > 0:
        try_sched_fifo(first['rt_priority'], label)
    if first['rt_cpu_latency_us'] >= 0:
        return hold_cpu_latency(first['rt_cpu_latency_us'], label)
    return None
