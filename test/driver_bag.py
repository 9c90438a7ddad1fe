"""A stand-in driver's bag (issue 31): a simulated trace published the way a real actuator
driver would - sensor_msgs/JointState (position, velocity of joint ``rod``), two
sensor_msgs/FluidPressure, the valve command as std_msgs/Float64 - written ROS-free with the
project's BagWriter. The topics are those of config/mappings/example.yaml."""
from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

from hydro_ftc.bag import cdr
from hydro_ftc.bag.writer import BagWriter

JOINTS = '/actuator/joint_states'
PA = '/actuator/pressure_a'
PB = '/actuator/pressure_b'
CMD = '/actuator/valve_command'
EXAMPLE_MAP = Path(__file__).resolve().parent.parent / 'config' / 'mappings' / 'example.yaml'


def write_driver_bag(path: Path, trace: Mapping[str, np.ndarray], pressure_factor: float = 1.0,
                     joint: str = 'rod', command_delay_ns: int = 200_000,
                     drop: np.ndarray | None = None, t0_ns: int = 1_700_000_000_000_000_000,
                     pressure_type: str = cdr.FLUID_PRESSURE,
                     pressure_topics: tuple = (PA, PB)) -> Path:
    """The bag of ``trace`` (simulated: ``t_s``, ``y_m``, ``v_mps``, ``p1_pa``, ``p2_pa``,
    ``u_v``): per sample a JointState and the two pressures at t_k (pressures divided by
    ``pressure_factor``: 1e5 writes bar), the command at t_k + ``command_delay_ns``;
    ``drop``: samples whose pressure messages are not written (a late driver)."""
    pa, pb = pressure_topics
    dropped = set(np.flatnonzero(drop).tolist()) if drop is not None else set()
    with BagWriter(path) as w:
        w.add_topic(JOINTS, cdr.JOINT_STATE)
        w.add_topic(pa, pressure_type)
        w.add_topic(pb, pressure_type)
        w.add_topic(CMD, cdr.FLOAT64)
        enc_p = (cdr.encode_fluid_pressure if pressure_type == cdr.FLUID_PRESSURE
                 else (lambda ns, v: cdr.encode_float64(v)))
        names = ['other', joint]
        cols = [np.asarray(trace[f], dtype=float).tolist()
                for f in ('t_s', 'y_m', 'v_mps', 'p1_pa', 'p2_pa', 'u_v')]
        for i, (t, y, v, p1, p2, u) in enumerate(zip(*cols)):
            ns = t0_ns + int(round(t * 1e9))
            w.write(JOINTS, cdr.encode_joint_state(ns, names, [0.0, y], [0.0, v]), ns)
            if i not in dropped:
                w.write(pa, enc_p(ns, p1 / pressure_factor), ns + 1000)
                w.write(pb, enc_p(ns, p2 / pressure_factor), ns + 2000)
            w.write(CMD, cdr.encode_float64(u), ns + command_delay_ns)
    return path
