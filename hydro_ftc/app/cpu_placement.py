"""CPU placement of the graph's processes (``hydro-ftc run --cpus``); no ROS needed."""
import os
from typing import Dict, Iterable, Optional, Set

LOOP_NODES = ('plant', 'controller', 'detector')
PLACEABLE = LOOP_NODES + ('recorder',)
CONTROLLER_RT_PRIORITY = 20
"""realtime: the controller's SCHED_FIFO priority (the others keep ``rt_priority``, 10): with
``--cpus auto`` it shares a CPU with detector and recorder and is on the state->command path.
At equal priority the state->command latency p99 was 2.0-10 ms there, at 20 0.6-0.8 ms."""


def cpu_placement(spec: Optional[str], mode: str = 'lockstep',
                  available: Optional[Iterable[int]] = None) -> Dict[str, Set[int]]:
    """Per-process CPU sets from ``--cpus`` (``{name: set of cpu ids}``; empty = no pinning).

    ``auto`` (with two or more CPUs allowed; with one nothing is pinned), measured on this
    2-vCPU VM (docs/notes.md §4, "Lockstep speed", "Realtime mode"):

    * lockstep: nothing pinned (the same as ``off``). The loop is serial on the plant <->
      controller round trip; the detector (its flag k-1 is needed only at sample k) and the
      recorder can work beside it, and the kernel puts each woken process on whichever CPU is
      idle. Every pinned layout measured was slower than none on the shared 2-vCPU machine
      (benchmarks/bench_graph.py, 6 s of Case 1, median of 3, recorder on): the former default
      plant+controller+detector on CPU 0 / recorder on CPU 1 1236 steps/s against 1499
      unpinned; without the recorder 1388-1464 against 1638-2101; plant and controller apart
      (0/1) 846, detector apart 887. A pinned CPU cannot escape another busy process there.
      The recorder alone on the second CPU (its own process, the composed loop unpinned) did
      not pay either (10 s of Case 1, interleaved with ``off``: 9,848 against 11,341 steps/s
      over 5 runs, 8,398 against 6,968 over 3 in another window; docs/notes.md §4).
    * realtime: the plant alone on the first CPU; controller, detector and recorder on the
      second (the launcher also gives the controller a higher SCHED_FIFO priority,
      :data:`CONTROLLER_RT_PRIORITY`, so that it runs first when a state arrives there). The
      plant's tick then never waits behind another node's equal-priority FIFO thread (all
      three loop nodes on one CPU was the worst placement for realtime).

    ``off``: no pinning. Otherwise ``NAME=CPU[+CPU...]`` items separated by commas, e.g.
    ``plant=0,controller=0,detector=1,recorder=1``. A bad item raises ValueError naming it.
    """
    allowed = sorted(available if available is not None else os.sched_getaffinity(0))
    spec = (spec or 'auto').strip()
    if spec == 'off':
        return {}
    if spec == 'auto':
        if len(allowed) < 2:
            return {}
        first, second = {allowed[0]}, {allowed[1]}
        if mode == 'realtime':
            return {'plant': first, 'controller': second, 'detector': second,
                    'recorder': second}
        return {}
    out = {}
    for item in spec.split(','):
        name, sep, cpus = item.partition('=')
        name = name.strip()
        if not sep or name not in PLACEABLE:
            raise ValueError(f'--cpus item {item!r}: expected NAME=CPU[+CPU...] with NAME one '
                             f'of {", ".join(PLACEABLE)}')
        try:
            ids = {int(c) for c in cpus.split('+')}
        except ValueError:
            raise ValueError(f'--cpus item {item!r}: CPU ids must be integers') from None
        bad = sorted(ids - set(allowed))
        if bad:
            raise ValueError(f'--cpus item {item!r}: CPU {bad} not available (allowed: '
                             f'{allowed})')
        out[name] = ids
    return out
