"""The simulated time a recorded message carries, by which a recorder with
``sim_time_from_clock`` dates it (:mod:`hydro_ftc.ros.recorder_node`): ``/clock`` its time, a
1-row per-sample record its own ``t_s``, the rows of a lockstep log each their t_k. Pure, no
ROS."""
from __future__ import annotations

import struct
from typing import Callable

from ..core.topics import CLOCK, RECORDS
from .cdr import RawCodec

_CLOCK_CDR = struct.Struct('<iI')
_SAMPLE_CODECS = {r.topic: RawCodec(r.fields) for r in RECORDS if not r.batched}


def clock_ns_of(data: bytes) -> int | None:
    """Nanoseconds of a serialized rosgraph_msgs/Clock (little-endian CDR), else None (the
    recorder's fast path; :func:`hydro_ftc.bag.cdr.decode_clock` decodes any)."""
    if len(data) >= 12 and data[1] == 1:  # encapsulation CDR_LE
        sec, nanosec = _CLOCK_CDR.unpack_from(data, 4)
        return sec * 1_000_000_000 + nanosec
    return None


def sim_time_reader(topic: str) -> Callable[[bytes], int | None] | None:
    """The function giving the simulated time (ns) a message of ``topic`` carries, or None
    for a topic that carries none: ``/clock`` its time, a 1-row per-sample record
    (``/hydro/state``, ``/hydro/command``, ``/hydro/detector_status``) its own ``t_s``
    (:meth:`RawCodec.sample_time_ns`; bytes of another layout give None)."""
    if topic == CLOCK:
        return clock_ns_of
    codec = _SAMPLE_CODECS.get(topic)
    return codec.sample_time_ns if codec is not None else None


def log_times_ns(t_s: list[float], sim_ns: list[int]) -> list[int]:
    """Log times (ns) of rows dated ``t_s`` (s): each its own t_k, a row without a valid one
    (negative, NaN, past 2^63 ns) the latest time so far; ``sim_ns[0]``, the latest, is
    advanced."""
    out = []
    latest = sim_ns[0]
    for t in t_s:
        ns = round(t * 1e9) if 0.0 <= t < 9.2e9 else latest
        if ns > latest:
            latest = ns
        out.append(ns)
    sim_ns[0] = latest
    return out
