"""What identify and design-threshold read and write (issue 31): the trace of a recording -
a driver's bag through a mapping file or a hydro_ftc bag - and a ``ros__parameters`` file of a
model (no ROS import)."""
from __future__ import annotations

import json
from typing import Any, Dict, Optional

import numpy as np

from ..core.mapping import load_mapping
from ..core.metrics import fault_in_force
from ..core.params import Scenario, load_scenario


def recording_trace(bag: str, map_path: Optional[str], params: Optional[str]
                    ) -> tuple[Dict[str, np.ndarray], Scenario, float, list]:
    """(trace with u_v = the command held before each sample, base scenario, period, notes)
    of a driver's bag (``map_path``) or of a project bag."""
    if map_path:
        from .mapped_bag import load_mapped_trace
        mapping = load_mapping(map_path)
        scenario = load_scenario(params)
        trace, notes = load_mapped_trace(bag, mapping, scenario.plant.ki_apv)
        return trace, scenario, mapping.period_s, notes
    from .trace_from_bag import load_run
    run = load_run(bag, params, keep_trace=True, plot_points=None)
    tr = dict(run.trace or {})
    held = np.asarray(tr.get('u_applied_v', np.full(len(tr['t_s']), np.nan)), dtype=float)
    if not np.all(np.isfinite(held)):   # no truth: the command of the sample before
        u = np.asarray(tr['u_v'], dtype=float)
        held = np.concatenate([[0.0], u[:-1]])
    tr['u_v'] = held
    notes = list(run.warnings)
    in_force = fault_in_force(tr)
    if in_force.any():  # identify and --from-bag assume a fault-free recording
        onset = float(np.asarray(tr['t_s'])[np.argmax(in_force)])
        notes.append(f'{bag}: the recorded truth has a fault in force from t = {onset:.3f} s; '
                     'the results assume a fault-free recording (record one without a fault)')
    return tr, run.scenario, run.scenario.sim.control_period_s, notes


GROUPS = ('plant', 'design', 'detector', 'trajectory', 'sim')
"""The groups a written parameter file holds (the physics and the detector; no fault, no
sensor model: a real actuator has its own)."""


def parameters_text(values: Dict[str, Any], header: list[str],
                    comments: Optional[Dict[str, str]] = None) -> str:
    """A ``ros__parameters`` file (``/**``: every node) of the flat ``values`` of
    :data:`GROUPS`, each value typed as ROS 2 reads it back, ``comments`` at the end of their
    key's line, ``header`` lines first (as comments)."""
    comments = comments or {}
    lines = [f'# {h}' for h in header] + ['/**:', '  ros__parameters:']
    for g in GROUPS:
        lines.append(f'    {g}:')
        for key, value in values.items():
            if key.startswith(g + '.'):
                note = f'  # {comments[key]}' if key in comments else ''
                lines.append(f'      {key.split(".", 1)[1]}: {_yaml_value(value)}{note}')
    return '\n'.join(lines) + '\n'


def _yaml_value(value: Any) -> str:
    """A value as ROS 2 reads it back with its type: floats with a dot (``1.0e-05``)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        text = repr(value)
        mant, _, exp = text.partition('e')
        if '.' not in mant:
            mant += '.0'
        return f'{mant}e{exp}' if exp else mant
    if isinstance(value, str):
        return json.dumps(value)
    return str(value)
