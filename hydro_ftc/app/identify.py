"""``hydro-ftc identify BAG [--map MAP.yaml] [--params BASE.yaml] --out params.yaml``: the
actuator's parameters from a fault-free recording (:mod:`hydro_ftc.core.identify`, issue 31).

The bag is a driver's (``--map``: :mod:`hydro_ftc.analysis.mapped_bag`) or the project's own
(its trace, :func:`hydro_ftc.analysis.trace_from_bag.load_run`). ``--params`` is the base
parameter file with what is known (geometry, P_s, P_r, k_i, the valve dynamics, the design's
S_f): default, the bag's own run parameters, else config/hydro_ftc.yaml. Writes a
``ros__parameters`` file (:func:`params_text`, through :func:`hydro_ftc.output.write_text`: no
overwrite without ``--force``) that ``simulate`` and the nodes take as it is - the base file's
values with the identified ones in place, each with its 95 % interval as a comment - and a
report directory (``--report``, default ``<out>_report``): ``identification.json`` and
``fit.png`` (measured vs model force and chamber flows).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, Dict


from ..core.identify import (DEFAULT_CUTOFF_HZ, NAMES, Identification, IdentificationError,
                             Known, identify, parameter_values, sf_limit)
from ..analysis.recording import parameters_text, recording_trace
from ..core.mapping import MappingError
from ..core.params import ParameterError, Scenario

PROG = 'hydro-ftc identify'
REPORT_ENTRIES = ('identification.json', 'fit.png')
UNIT_KEYS = {'m_kg': 'plant.m_kg', 'b_nspm': 'plant.b_nspm', 'fc_n': 'plant.fc_n',
             'f_load_n': 'plant.fe_n', 'beta_e_pa': 'plant.beta_e_pa',
             'cl_m3ps_pa': 'plant.cl_m3ps_pa', 'kq': 'plant.kq'}
"""Estimate -> the parameter it is written to."""


def params_text(ident: Identification, base: Scenario, source: str) -> str:
    """The identified file: the base scenario's values of :data:`GROUPS` with the identified
    ones in place (intervals as comments)."""
    values = base.flat()
    known = Known.of_scenario(base)
    values.update(parameter_values(ident, known))
    comments: Dict[str, str] = {}
    for name, key in UNIT_KEYS.items():
        e = ident.estimates[name]
        comments[key] = (f'identified, 95 %: [{e.low:.4g}, {e.high:.4g}]'
                         + (f'; WARNING: {e.warning}' if e.warning else ''))
    comments['plant.fs_n'] = 'no Stribeck hump identified: = fc_n'
    comments['design.a_f_n'] = (f'f_c / S_f(inf) = fc_n / {sf_limit(known):.4g}: A_f S_f(v) '
                                f'tends to f_c')
    return parameters_text(values, [f'hydro-ftc identify {source}', 'the identified model: '
                                    'the base parameters with the estimates in place '
                                    '(docs/identification.md)'], comments)


def result_json(ident: Identification, base: Scenario) -> Dict[str, Any]:
    known = Known.of_scenario(base)
    est = {k: {'value': e.value, 'low95': e.low, 'high95': e.high, 'vif': e.vif,
               'parameter': UNIT_KEYS[k], 'name': NAMES[k], 'warning': e.warning}
           for k, e in ident.estimates.items()}
    return {'estimates': est, 'design_a_f_n': ident.value('fc_n') / sf_limit(known),
            'residuals': ident.residuals, 'warnings': ident.warnings,
            'samples_fitted': ident.samples, 'duration_s': ident.duration_s,
            'cutoff_hz': ident.cutoff_hz}


def plot_fit(ident: Identification, path: Path) -> Path:
    """Measured vs model: the force of (1) and the two chambers' flows of (4)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    s = ident.signals
    t = s['t_s']
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, (meas, model, label, scale) in zip(axes, (
            ('force_n', 'force_model_n', 'A1 P1 - A2 P2, filtered (N)', 1.0),
            ('flow1_m3ps', 'flow1_model_m3ps', 'A1 dy/dt, chamber 1 (L/min)', 6e4),
            ('flow2_m3ps', 'flow2_model_m3ps', 'A2 dy/dt, chamber 2 (L/min)', 6e4))):
        ax.plot(t, s[meas] * scale, lw=0.8, label='measured')
        ax.plot(t, s[model] * scale, lw=0.8, ls='--', label='identified model')
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc='upper right')
    axes[-1].set_xlabel('time t (s)')
    axes[0].set_title('identification: measured vs model (eqs (1), (4))', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def summary_lines(ident: Identification, base: Scenario) -> list[str]:
    known = Known.of_scenario(base)
    out = []
    for k, e in ident.estimates.items():
        out.append(f'{NAMES[k]:<42} {e.value:>11.5g}  95 %: [{e.low:.5g}, {e.high:.5g}]'
                   + ('  (!)' if e.warning else ''))
    out.append(f'{"design amplitude A_f = f_c / S_f(inf) (N)":<42} '
               f'{ident.value("fc_n") / sf_limit(known):>11.5g}')
    for eq, r in ident.residuals.items():
        out.append(f'residual, {eq} equation: RMS {r["rms"]:.4g} {r["unit"]}, R^2 '
                   f'{r["r2"]:.6f}')
    return out


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=PROG, description=(
        'identify m, B, A_f, the constant load, beta_e, C_l and k_q from a fault-free '
        'recording (least squares on the motion and pressure equations, docs/identification.md)'))
    ap.add_argument('bag', help='the recording (a rosbag2 MCAP bag directory)')
    ap.add_argument('--map', default=None, help='mapping file of a driver\'s topics '
                    '(docs/identification.md); without it the bag is a hydro_ftc bag')
    ap.add_argument('--params', default=None, help='base parameter file with the known '
                    'geometry, P_s, P_r, k_i and valve dynamics (default: the bag\'s own run '
                    'parameters, or config/hydro_ftc.yaml with --map)')
    ap.add_argument('--out', required=True, help='the identified ros__parameters file')
    ap.add_argument('--report', default=None, help='report directory (default <out>_report)')
    ap.add_argument('--cutoff-hz', type=float, default=DEFAULT_CUTOFF_HZ,
                    help=f'cutoff of the derivative filter (Hz, default {DEFAULT_CUTOFF_HZ:g})')
    ap.add_argument('--force', action='store_true', help='replace existing outputs')
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from ..output import EXIT_OUTPUT, OutputError, Staged, check_output, write_text
    report = args.report or str(Path(args.out).with_suffix('')) + '_report'
    inputs = [args.bag, args.map, args.params]
    try:
        check_output(args.out, 'file', inputs, args.force)
        check_output(report, 'dir', inputs, args.force, entries=REPORT_ENTRIES)
    except OutputError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return EXIT_OUTPUT
    if not (args.cutoff_hz > 0 and math.isfinite(args.cutoff_hz)):
        print(f'{PROG}: --cutoff-hz {args.cutoff_hz}: must be > 0', file=sys.stderr)
        return 2
    from ..analysis.trace_from_bag import BagContentError
    try:
        trace, base, period, notes = recording_trace(args.bag, args.map, args.params)
        ident = identify(trace, Known.of_scenario(base), period, args.cutoff_hz)
    except (FileNotFoundError, ParameterError, MappingError, BagContentError,
            IdentificationError) as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return 2
    for n in notes:
        print(f'note: {n}', file=sys.stderr)
    for line in summary_lines(ident, base):
        print(line)
    for w in ident.warnings:
        print(f'warning: {w}', file=sys.stderr)
    text = params_text(ident, base, args.bag)
    try:
        path = write_text(args.out, text, inputs, args.force)
        with Staged(report, 'dir', inputs, args.force, entries=REPORT_ENTRIES) as stage:
            (stage.path / 'identification.json').write_text(
                json.dumps(result_json(ident, base), indent=1) + '\n')
            plot_fit(ident, stage.path / 'fit.png')
    except OutputError as exc:
        print(f'{PROG}: {exc}', file=sys.stderr)
        return EXIT_OUTPUT
    print(f'parameters: {path}', file=sys.stderr)
    print(f'report: {stage.out}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
