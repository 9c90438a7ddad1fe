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
    2-vCPU VM (docs/architecture.md, "Lockstep speed", "Realtime mode"):

    * lockstep: plant, controller and detector share the first CPU, the recorder gets the
      second. A DDS delivery that wakes a thread on the other CPU costs ~2.5x the CPU of one on
      the same CPU (inter-processor wake-ups are VM exits), and the lockstep loop is serial
      (state -> command -> state), so one shared CPU runs it fastest.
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
        return {**{n: first for n in LOOP_NODES}, 'recorder': second}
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
