"""Parameters of the plant, the design model, the detector, the fault and a run (no ROS import).

**One declaration per parameter.** Every parameter is declared once, in :data:`SPECS` (the
physics and the run) or :data:`NODE_SPECS` (graph-node settings): its dotted name (the ROS 2
parameter name, e.g. ``plant.m_kg``), type, allowed range, unit, default, meaning, whether it may
change while a graph runs (``live``) and its readable name (:func:`display_name`). Everything
else is derived from it, in the manner of generate_parameter_library:

* the typed dataclasses (:class:`PlantParams`, ...): their field names and types are checked
  against the declaration and their defaults filled from it when this module is imported
  (:func:`_declared`); a field that is not declared, or a declared key without a field, is an
  ImportError;
* :data:`DEFAULTS`, the defaults check of the shipped ``config/hydro_ftc.yaml`` (the paper's
  Tables 1-3, ROS 2 ``ros__parameters`` form under ``/**``, shared by every node so plant,
  controller and detector cannot disagree; test/test_params_declaration.py fails when the file
  and the declaration disagree) and of the scenario files;
* which parameters each node declares and its start-up validation
  (:mod:`hydro_ftc.core.node_params`), the ROS descriptors (:mod:`hydro_ftc.ros.params`);
* the readable names of the reports (:func:`display_name`) and the "did you mean" hint of every
  unknown-key error (:func:`did_you_mean`: run, simulate, campaign, nodes);
* the parameter table of docs/parameters.md (:func:`hydro_ftc.docs_tables.parameter_table`).

A scenario file (``config/scenarios/*.yaml``) has the ROS 2 form and overrides a subset.
:func:`load_scenario` merges defaults and scenario, validates every value (type, sign, range
and the cross-field rules of :func:`check_relations`) and returns a typed :class:`Scenario`.
Errors are :class:`ParameterError` naming the file, the key, the value and the allowed range.
"""
from __future__ import annotations

import difflib
import math
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import (Any, Callable, Dict, Iterable, List, Mapping, NoReturn, Optional, Tuple,
                    TypeVar, Union)

import yaml

from . import loader
from .topics import DEFAULT_BATCH

INF = math.inf


def yaml_load(text: str) -> Any:
    """Parse YAML text the way ROS 2 parameter files are parsed (scientific floats); no
    aliases. The one implementation: :func:`hydro_ftc.core.loader.yaml_document`."""
    return loader.yaml_document(text)


class ParameterError(ValueError):
    """A parameter value is missing, of the wrong type, or outside its allowed range."""


KIND_TYPES = {'float': float, 'int': int, 'bool': bool, 'str': str}
"""Python type of each declared ``kind`` (the dataclass field types)."""


yaml_reason = loader.yaml_reason


def load_yaml_file(path: Union[str, Path]) -> Any:
    """Parsed YAML document of ``path``; any failure is a :class:`ParameterError` naming it.

    The file must be a regular file of at most :data:`~hydro_ftc.core.loader.MAX_INPUT_BYTES`,
    UTF-8 (the error gives the line and byte of the first bad byte), parse as YAML, without
    aliases or duplicate keys (:func:`hydro_ftc.core.loader.load_yaml`).
    """
    return loader.load_yaml(path, 'parameter file', error=ParameterError)


@dataclass(frozen=True)
class Spec:
    """The declaration of one parameter.

    ``kind`` is 'float', 'int', 'bool' or 'str'; ``lo``/``hi`` (open or closed) bound numbers,
    ``choices`` strings; ``default`` is the value of ``config/hydro_ftc.yaml`` (checked against
    the spec on construction); ``live``: may be changed while a graph runs (``ros2 param set``;
    all others are read-only there); ``label``: the readable name without the unit (default
    derived from the key, see :func:`display_name`).
    """

    name: str
    kind: str
    lo: float = -INF
    hi: float = INF
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple = ()
    unit: str = ''
    description: str = ''
    default: Any = None
    live: bool = False
    label: str = ''

    def __post_init__(self) -> None:
        if self.kind not in KIND_TYPES:
            raise ValueError(f'{self.name}: kind {self.kind!r} is not one of {sorted(KIND_TYPES)}')
        if self.default is None:
            raise ValueError(f'{self.name}: no default declared')
        checked = self.check(self.default, f'declaration of {self.name}')
        if type(checked) is not type(self.default):
            object.__setattr__(self, 'default', checked)

    def range_text(self) -> str:
        """Human-readable allowed range, used in error messages and ROS descriptors."""
        if self.choices:
            return 'one of ' + ', '.join(repr(c) for c in self.choices)
        if self.kind in ('bool', 'str'):
            return self.kind
        lo = '(' if self.lo_open else '['
        hi = ')' if self.hi_open else ']'
        return f'{lo}{self.lo:g}, {self.hi:g}{hi}'

    def check(self, value: Any, source: str) -> Any:
        """Return ``value`` converted to this spec's type, or raise ParameterError."""
        where = f'{source}: key {self.name!r}'
        if self.kind == 'bool':
            if not isinstance(value, bool):
                raise ParameterError(f'{where}: value {_short(value)} is not a bool (true/false)')
            return value
        if self.kind == 'str':
            if not isinstance(value, str):
                raise ParameterError(f'{where}: value {_short(value)} is not a string')
            if self.choices and value not in self.choices:
                raise ParameterError(f'{where}: value {_short(value)} not allowed; allowed: '
                                     f'{self.range_text()}')
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f'{where}: value {_short(value)} is not a number; allowed range '
                                 f'{self.range_text()} {self.unit}'.rstrip())
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f'{where}: value {_short(value)} is not finite; allowed range '
                                 f'{self.range_text()} {self.unit}'.rstrip())
        try:
            number = float(value)
        except OverflowError:  # an int too large for a float
            raise ParameterError(f'{where}: value {_short(value)} outside the allowed range '
                                 f'{self.range_text()} {self.unit}'.rstrip()) from None
        if self.kind == 'int':
            if isinstance(value, float) and not value.is_integer():
                raise ParameterError(f'{where}: value {_short(value)} is not an integer; allowed '
                                     f'range {self.range_text()}')
            value = int(value)
        else:
            value = number
        below = value <= self.lo if self.lo_open else value < self.lo
        above = value >= self.hi if self.hi_open else value > self.hi
        if below or above:
            raise ParameterError(f'{where}: value {_short(value)} outside the allowed range '
                                 f'{self.range_text()} {self.unit}'.rstrip())
        return value


def _short(value: object, limit: int = 60) -> str:
    """How an error shows ``value`` (:func:`hydro_ftc.core.loader.describe`: a short scalar,
    else its type and size; a 4000-digit int or an expanded list must not flood the log)."""
    return loader.describe(value, limit)


_key = loader.describe_key
"""How an error shows a key of a file (quoted only if it looks like a name)."""


def _f(name: str, default: float, lo: float = -INF, hi: float = INF, unit: str = '',
       description: str = '', lo_open: bool = False, hi_open: bool = False, live: bool = False,
       label: str = '') -> Spec:
    return Spec(name, 'float', lo, hi, lo_open, hi_open, (), unit, description, default, live,
                label)


def _pos(name: str, default: float, unit: str = '', description: str = '', hi: float = INF,
         live: bool = False, label: str = '') -> Spec:
    return _f(name, default, 0.0, hi, unit, description, lo_open=True, live=live, label=label)


def _nonneg(name: str, default: float, unit: str = '', description: str = '', hi: float = INF,
            live: bool = False, label: str = '') -> Spec:
    return _f(name, default, 0.0, hi, unit, description, live=live, label=label)


def _s(name: str, default: str, choices: Iterable[str], description: str = '',
       label: str = '') -> Spec:
    return Spec(name, 'str', choices=tuple(choices), description=description, default=default,
                label=label)


def _b(name: str, default: bool, description: str = '', live: bool = False,
       label: str = '') -> Spec:
    return Spec(name, 'bool', description=description, default=default, live=live, label=label)


SPECS = {s.name: s for s in [
    # --- Plant: Table 1 and eqs (1)-(12) -------------------------------------------------
    _pos('plant.m_kg', 40.0, 'kg', 'total mass of the load m (1)'),
    _pos('plant.a1_m2', 1.92e-4, 'm^2', 'ram area A1 of chamber 1 (1), (4)', hi=1.0),
    _pos('plant.a2_m2', 1.92e-4, 'm^2', 'ram area A2 of chamber 2 (1), (4)', hi=1.0),
    _nonneg('plant.b_nspm', 45.0, 'N*s/m', 'viscous friction coefficient B (2)'),
    _nonneg('plant.fc_n', 52.0, 'N', 'Coulomb friction level f_c (3)'),
    _nonneg('plant.fs_n', 78.0, 'N', 'stiction friction level f_s (3), >= f_c'),
    _pos('plant.stribeck_velocity_mps', 0.013, 'm/s', 'Stribeck velocity ydot_s (3)'),
    _pos('plant.stribeck_sigma', 2.0, '', 'Stribeck exponent sigma (3)', hi=10.0),
    _pos('plant.friction_reg_mps', 1.0e-3, 'm/s', 'sgn(v) in (3) regularised as tanh(v/reg)',
         hi=0.1),
    _pos('plant.beta_e_pa', 2.0e8, 'Pa', 'effective bulk modulus beta_e = beta_1 = beta_2 (4)'),
    _pos('plant.v01_m3', 1.76e-4, 'm^3', 'chamber 1 volume at y = 0, V01 (4)'),
    _pos('plant.v02_m3', 1.76e-4, 'm^3', 'chamber 2 volume at y = 0, V02 (4)'),
    _nonneg('plant.cl_m3ps_pa', 8.9e-12, 'm^3/(s*Pa)',
            'normal internal leakage coefficient C_l (5)'),
    _pos('plant.kq', 9.92e-6, 'm^3/(s*A*sqrt(Pa))',
         'servovalve flow gain k_q = k_q1 = k_q2 (6)-(7)'),
    _pos('plant.ps_pa', 7.0e6, 'Pa', 'supply pressure P_s (6)'),
    _nonneg('plant.pr_pa', 0.0, 'Pa', 'return pressure P_r (6), < P_s'),
    _pos('plant.ki_apv', 4.0e-3, 'A/V', 'servovalve gain k_i (9)-(10)'),
    _pos('plant.omega_v_radps', 628.0, 'rad/s', 'servovalve natural frequency omega_v (10)'),
    _pos('plant.zeta_v', 0.7, '', 'servovalve damping ratio zeta_v (10)', hi=10.0),
    _pos('plant.tau_v_s', 1.6e-3, 's',
         'servovalve time constant tau_v of the first-order model (9)'),
    _s('plant.valve_model', 'second_order', ('static', 'first_order', 'second_order'),
       'servovalve: static x_v = k_i u, first order (9) or second order (10)'),
    _pos('plant.u_max_v', 10.0, 'V', 'input saturation |u| <= u_max'),
    _f('plant.y_min_m', -0.5, -10.0, 0.0, 'm', 'lower stroke limit (end stop)'),
    _f('plant.y_max_m', 0.5, 0.0, 10.0, 'm', 'upper stroke limit (end stop)'),
    _f('plant.y0_m', 0.0, -10.0, 10.0, 'm', 'initial position'),
    _f('plant.v0_mps', 0.0, -10.0, 10.0, 'm/s', 'initial velocity'),
    _nonneg('plant.p1_0_pa', 3.5e6, 'Pa', 'initial chamber 1 pressure, in [P_r, P_s]'),
    _nonneg('plant.p2_0_pa', 3.5e6, 'Pa', 'initial chamber 2 pressure, in [P_r, P_s]'),
    _f('plant.fe_n', 0.0, unit='N', description='constant external force F_e (1)'),
    _nonneg('plant.fe_amp_n', 0.0, 'N', 'amplitude of a sinusoidal external force F_e (1)'),
    _nonneg('plant.fe_freq_hz', 0.0, 'Hz', 'frequency of the sinusoidal external force'),
    _f('plant.fe_step_n', 0.0, unit='N', description='external force step added to F_e from '
       'plant.fe_step_t_s on (a load step)'),
    _nonneg('plant.fe_step_t_s', 0.0, 's', 'time of the external force step'),
    _s('plant.friction_model', 'stribeck', ('stribeck', 'karnopp'),
       'stribeck: (2)-(3) with sgn regularised as tanh(v/friction_reg_mps); karnopp: (2)-(3) '
       'with a stick band |v| < karnopp_velocity_mps (stick-slip)'),
    _pos('plant.karnopp_velocity_mps', 1.0e-4, 'm/s', 'karnopp: half-width of the stick band',
         hi=0.1),
    _pos('plant.orifice_reg_pa', 1.0e4, 'Pa',
         'sqrt(|dP|) is replaced by the linear dP/sqrt(reg) for |dP| < reg (finite slope)',
         hi=1e6),
    Spec('plant.substeps', 'int', 1, 10000, unit='', default=2, description=(
        'RK4 integration substeps per control period')),
    # --- Fault: Table 3 and eqs (11)-(12) ------------------------------------------------
    _nonneg('fault.ct', 0.0, 'm^3/(s*sqrt(Pa))',
            'fault leakage coefficient C_t (11); 0 = no fault', hi=1e-3, live=True,
            label='fault leak coefficient C_t'),
    _pos('fault.mu', 10.0, '1/s', 'rate of fault evolution mu (12)', live=True,
         label='fault evolution rate mu'),
    _nonneg('fault.t_f_s', 6.0, 's', 'time of occurrence T_f (12)', live=True,
            label='fault onset T_f'),
    # the other fault classes (issue 17, docs/isolation.md): onset T_f and profile (12) shared
    _nonneg('fault.ext_leak_a_ct', 0.0, 'm^3/(s*sqrt(Pa))', 'external leak chamber 1 -> tank: '
            'q = eta C sqrt(max(P1 - P_r, 0)); 0 = none', hi=1e-3, live=True,
            label='external leak coefficient, chamber 1'),
    _nonneg('fault.ext_leak_b_ct', 0.0, 'm^3/(s*sqrt(Pa))', 'external leak chamber 2 -> tank: '
            'q = eta C sqrt(max(P2 - P_r, 0)); 0 = none', hi=1e-3, live=True,
            label='external leak coefficient, chamber 2'),
    _nonneg('fault.supply_drop_pa', 0.0, 'Pa', 'supply pressure P_s falls by eta x this; '
            '0 = none, < P_s - P_r', live=True, label='supply pressure drop'),
    _f('fault.p1_bias_pa', 0.0, -1e8, 1e8, 'Pa', 'bias eta x this of the P1 measurement (the '
       'plant is healthy); 0 = none', live=True, label='P1 sensor bias'),
    _f('fault.p2_bias_pa', 0.0, -1e8, 1e8, 'Pa', 'bias eta x this of the P2 measurement (the '
       'plant is healthy); 0 = none', live=True, label='P2 sensor bias'),
    _f('fault.friction_scale', 1.0, 0.0, 100.0, '', 'F_c, F_s and B multiplied by '
       '1 + eta (scale - 1); 1 = none', live=True, label='friction scale'),
    _f('fault.valve_gain_scale', 1.0, 0.0, 10.0, '', 'servovalve flow gain k_q multiplied by '
       '1 + eta (scale - 1); 1 = none', lo_open=True, live=True, label='valve flow gain scale'),
    # --- Design model and controller: Table 2, Section 4, eqs (13)-(36), (47) --------------
    _nonneg('design.a_f_n', 52.0, 'N',
            'Coulomb friction amplitude A_f of the design model (13)'),
    _s('design.sf_shape', 'atan', ('atan', 'tanh'),
       'shape S_f (13): atan(slope*v) (Table 2) or tanh(slope*v)'),
    _pos('design.sf_slope_spm', 900.0, 's/m', 'slope of S_f at v = 0 (Table 2: 900)'),
    _pos('design.k1', 10.0, '1/s', 'feedback gain k1 for z1 (24)'),
    _pos('design.k2s1', 2000.0, 'N*s/m', 'feedback gain k2s1 for z2 (26)'),
    _nonneg('design.delta_d_n', 100.0, 'N',
            'bound delta_d of the uncertain nonlinearity (20b), (28)'),
    _pos('design.eps2', 1.0, 'W', 'design parameter epsilon_2 of alpha_2s2 (27), (29)'),
    _pos('design.k3s1', 50.0, '1/s', 'feedback gain k3s1 for z3 (34)'),
    _nonneg('design.delta_q', 7200.0, 'N/s',
            'tolerance level delta_q of the slight leak fault (36)-(37)'),
    _pos('design.eps3', 1.0e5, 'N^2/s', 'design parameter epsilon_3 of u_s2 (35), (38)'),
    _nonneg('design.theta_min', 0.0, 'm^3/(s*sqrt(Pa))', 'lower bound of theta = C_t (20a)'),
    _nonneg('design.theta_max', 6.0e-7, 'm^3/(s*sqrt(Pa))', 'upper bound of theta = C_t (20a)'),
    _nonneg('design.gamma', 1e-21, '', 'adaptation gain Gamma (47) (Section 4: 1e-21)'),
    _s('design.acceleration', 'measured', ('measured', 'model'),
       'acceleration in (33): measured plant acceleration (paper) or the design-model estimate'),
    _b('design.adapt_when_saturated', True,
       'false: hold theta_hat while |u| is saturated (anti-windup; the paper adapts always)'),
    _s('design.controller', 'ftc', ('nrc', 'ftc'),
       'nrc: theta_hat = 0 always (34); ftc: adaptation (47) while I_m = 1',
       label='controller (nrc / ftc)'),
    _s('design.adapt_on', 'internal_leak', ('internal_leak', 'detection'),
       'ftc: when (47) adapts while I_m = 1; internal_leak: while the isolation names an '
       'internal leak or is undecided; detection: always, as in the paper',
       label='FTC adapts on'),
    # --- Detector: eqs (39), (42), (45), (46) ---------------------------------------------
    _nonneg('detector.persistence_s', 0.0, 's',
            'V3 > Vr must hold this long before I_m = 1 ("for a period time", Sec. 3.4)',
            hi=10.0, live=True, label='detector persistence'),
    _b('detector.latch', True, 'once I_m = 1 it stays 1 until cleared', live=True,
       label='detector latch'),
    _f('detector.warn_ratio', 0.8, 0.0, 1.0, '', 'diagnostics WARN when V3/Vr exceeds this',
       lo_open=True, live=True, label='detector WARN ratio V3/Vr'),
    _nonneg('detector.gap_holdoff_s', 0.1, 's',
            'after a sample outside the design envelope, no decision (I_m held, violations not '
            'counted) until this long has passed with every sample inside; 0 = off', hi=10.0,
            live=True, label='detector gap hold-off'),
    # --- Isolation stage (issue 17, hydro_ftc/core/isolation.py, docs/isolation.md) --------
    # Read-only on the detector (its state - the filters and the weighted sums - is built for
    # one set of values); vary them offline or in campaigns.
    _pos('isolation.filter_tau_s', 0.02, 's', 'time constant tau of the first-order '
         'state-variable filter every signal of the residuals goes through', hi=1.0,
         label='isolation filter time constant'),
    _pos('isolation.window_s', 1.0, 's', 'memory of the exponentially weighted least-squares '
         'sums (weight exp(-T / this) per sample)', hi=100.0, label='isolation window'),
    _nonneg('isolation.warmup_s', 0.5, 's', 'no sums and no decision for this long after the '
            'first sample (the filters settle)', hi=100.0, label='isolation warm-up'),
    _nonneg('isolation.persistence_s', 0.2, 's', 'a candidate class must hold this long '
            'before it becomes the decision', hi=100.0, label='isolation persistence'),
    _pos('isolation.min_flow_lpm', 0.5, 'L/min', 'a flow class needs its RMS flow '
         '|theta| sqrt(F / sum w) at least this; also the energy level of a change point',
         hi=1e3, label='isolation minimum fault flow'),
    _f('isolation.min_explained', 0.5, 0.0, 1.0, '', 'a flow class (or a pressure bias) must '
       'explain at least this share of the continuity residual energy', lo_open=True,
       label='isolation minimum explained share'),
    _f('isolation.min_rss_ratio', 3.0, 1.0, 1e6, '', 'likelihood ratio of the best flow class to '
       'the runner-up, (1 - e_second) / (1 - e_best), at least this',
       label='isolation minimum likelihood ratio'),
    _pos('isolation.min_force_offset_n', 12.0, 'N', 'force-balance offset |c0| at least this for '
         'a pressure bias (or, unconfirmed by the flows, an unknown force)', hi=1e6,
         label='isolation minimum force offset'),
    _f('isolation.min_bias_fit', 0.3, 0.0, 1.0, '', 'a force offset is a pressure bias when the '
       'predicted continuity signature of that bias explains at least this share of the '
       'continuity residual energy', lo_open=True, label='isolation minimum bias fit'),
    _nonneg('isolation.min_excitation_n', 20.0, 'N', 'the force fit runs only while the friction '
            'regressor B v + A_f sgn(v) varies by at least this RMS over the window', hi=1e6,
            label='isolation minimum friction excitation'),
    _pos('isolation.min_unknown_flow_lpm', 1.0, 'L/min', 'a continuity residual of at least this '
         'RMS that no class explains is unknown', hi=1e3,
         label='isolation minimum unexplained flow'),
    _pos('isolation.min_friction_change', 0.4, '', 'friction: |c1|, the change of the friction '
         'relative to the design model\'s B v + A_f sgn(v), at least this', hi=100.0,
         label='isolation minimum friction change'),
    _nonneg('isolation.unknown_persistence_s', 1.0, 's', 'an unknown candidate must hold this '
            'long before it becomes the decision', hi=100.0,
            label='isolation unknown persistence'),
    _pos('isolation.change_window_s', 0.05, 's', 'memory of the short-term residual energy of '
         'the change-point test', hi=10.0, label='isolation change-point window'),
    _f('isolation.change_ratio', 4.0, 1.0, 1e6, '', 'a change point (restart of the sums) when '
       'the short-term residual energy and the window\'s differ by more than this factor',
       lo_open=True, label='isolation change-point ratio'),
    _nonneg('isolation.min_data_s', 0.3, 's', 'no new decision until the sums hold this much data '
            'since a restart', hi=100.0, label='isolation minimum data'),
    _nonneg('isolation.cavitation_margin_pa', 1.0e5, 'Pa', 'samples with a chamber within this of '
            'P_r or P_s are outside the model (4) and left out of the fit', hi=1e8,
            label='isolation cavitation margin'),
    _pos('isolation.coulomb_velocity_mps', 1.0e-3, 'm/s', 'sgn(v) of the Coulomb friction '
         'regressor A_f sgn(v) smoothed as tanh(v / this)', hi=1.0,
         label='isolation Coulomb regressor velocity'),
    # --- Reference trajectory -----------------------------------------------------------
    _s('trajectory.kind', 'paper', ('paper', 'ramp_hold'),
       "paper: atan(0.2 sin 2 pi t)(1 - exp(-0.1 t^3)); ramp_hold: constant-velocity ramp"),
    _pos('trajectory.ramp_velocity_mps', 0.1, 'm/s', 'ramp_hold: ramp velocity'),
    _pos('trajectory.ramp_duration_s', 1.0, 's', 'ramp_hold: duration of each ramp'),
    _nonneg('trajectory.hold_s', 1.0, 's', 'ramp_hold: hold time between ramps'),
    _pos('trajectory.sine_amplitude', 0.2, '', 'paper: the 0.2 in atan(0.2 sin(2 pi f t)) '
         '(the stroke amplitude is atan of it, in m)', hi=10.0),
    _pos('trajectory.frequency_hz', 1.0, 'Hz',
         'paper: the frequency f of the sine (Section 4: 1)', hi=100.0),
    # --- Measurement model between the plant's true state and what the loop sees --------
    Spec('sensor.seed', 'int', 0, 2 ** 31 - 1, default=0, description=(
        'seed of the measurement noise (numpy PCG64): same seed, same noise, offline and in '
        'the graph')),
    _nonneg('sensor.noise_y_m', 0.0, 'm', 'std dev of additive Gaussian noise on y (0 = off)'),
    _nonneg('sensor.noise_v_mps', 0.0, 'm/s', 'std dev of noise on the measured velocity'),
    _nonneg('sensor.noise_a_mps2', 0.0, 'm/s^2',
            'std dev of noise on the measured acceleration'),
    _nonneg('sensor.noise_p1_pa', 0.0, 'Pa', 'std dev of noise on P1'),
    _nonneg('sensor.noise_p2_pa', 0.0, 'Pa', 'std dev of noise on P2'),
    _nonneg('sensor.quant_y_m', 0.0, 'm',
            'position quantisation step (encoder resolution; 0 = off)'),
    _nonneg('sensor.quant_p1_pa', 0.0, 'Pa', 'P1 quantisation step (its ADC step; 0 = off)'),
    _nonneg('sensor.quant_p2_pa', 0.0, 'Pa', 'P2 quantisation step (its ADC step; 0 = off)'),
    _f('sensor.bias_y_m', 0.0, unit='m', description='constant bias on y'),
    _f('sensor.bias_v_mps', 0.0, unit='m/s', description='constant bias on the velocity'),
    _f('sensor.bias_a_mps2', 0.0, unit='m/s^2', description='constant bias on the acceleration'),
    _f('sensor.bias_p1_pa', 0.0, unit='Pa', description='constant bias on P1'),
    _f('sensor.bias_p2_pa', 0.0, unit='Pa', description='constant bias on P2'),
    _s('sensor.velocity', 'measured', ('measured', 'estimated'),
       'measured: v and a from their own sensors; estimated: backward differences of the '
       'measured position through a first-order low-pass (filter_cutoff_hz)'),
    _pos('sensor.filter_cutoff_hz', 200.0, 'Hz', 'estimated: cutoff of the first-order '
         'low-pass on each difference quotient', hi=1e5),
    # --- Design-model mismatch: the controller/detector model differs from the plant ----
    _f('mismatch.beta_e', 0.0, -0.9, 10.0, '', 'relative error of the design model\'s beta_e '
       '(design = plant * (1 + x))'),
    _f('mismatch.m', 0.0, -0.9, 10.0, '', 'relative error of the design model\'s mass m'),
    _f('mismatch.b', 0.0, -0.9, 10.0, '', 'relative error of the design model\'s viscous B'),
    _f('mismatch.cl', 0.0, -0.9, 10.0, '', 'relative error of the design model\'s leakage C_l'),
    _f('mismatch.v0', 0.0, -0.9, 10.0, '', 'relative error of the design model\'s V01 and V02'),
    _f('mismatch.kq', 0.0, -0.9, 10.0, '', 'relative error of the design model\'s valve flow '
       'gain k_q (g = k_q k_i of (14))'),
    # --- A run --------------------------------------------------------------------------
    _pos('sim.duration_s', 30.0, 's', 'simulated duration of the run', hi=1e6),
    _pos('sim.control_period_s', 0.001, 's',
         'control/detector sample period (zero-order hold)', hi=1.0),
]}

GROUPS = ('plant', 'fault', 'design', 'detector', 'isolation', 'trajectory', 'sensor', 'mismatch',
          'sim')

NODE_SPECS = {s.name: s for s in [
    Spec('mode', 'str', choices=('lockstep', 'realtime'), default='realtime', description=(
        'lockstep: the plant waits for the command of every sample (simulated time, '
        'deterministic); realtime: the plant ticks from a 1/T wall-clock timer')),
    Spec('observers', 'str', default='', description=(
        'comma-separated node names (e.g. recorder) that must be subscribed to every '
        'per-sample output topic before a node starts its part of the run; "" = none')),
    Spec('startup_timeout_s', 'float', 0.0, 3600.0, lo_open=True, unit='s', default=60.0,
         description='give up (exit 1) if the graph is not connected within this time'),
    Spec('diagnostics_rate_hz', 'float', 0.0, 100.0, lo_open=True, unit='Hz', default=4.0,
         description=('/diagnostics rate (detector: per simulated second in lockstep; plant: '
                      'wall clock)')),
    Spec('rt_priority', 'int', 0, 99, default=10, description=(
        'realtime mode: SCHED_FIFO priority tried at start-up (0 = do not try)')),
    Spec('rt_cpu_latency_us', 'int', -1, 1_000_000, unit='us', default=0, description=(
        'realtime mode: CPU wake-up latency request (/dev/cpu_dma_latency) held while the '
        'node runs, so that idle CPUs do not halt; -1 = no request')),
    Spec('batch', 'int', 1, 1000, default=DEFAULT_BATCH, description=(
        'rows per message of /hydro/plant_truth and /hydro/controller_status (lockstep: at '
        'least 100); the last message of a run holds the rest')),
    Spec('use_intra_process_comms', 'bool', default=True, description=(
        'composed nodes: per-sample topics delivered in-process, to DDS only for outside '
        'subscribers (as in rclcpp); false: all through DDS')),
    Spec('continuous', 'bool', default=True, description=(
        'true: run until stopped (Ctrl-C), ignoring sim.duration_s; false: end the run after '
        'sim.duration_s (hydro-ftc run sets false)')),
    Spec('command_timeout_s', 'float', 0.0, 10.0, lo_open=True, unit='s', default=0.02,
         description=(
             'plant, realtime: hold the fail-safe valve command once no valid command arrived '
             'for this long (ERROR on /diagnostics), until commands resume')),
    Spec('failsafe', 'str', choices=('zero', 'hold'), default='zero', description=(
        'plant fail-safe valve command: zero = 0 V (spool centred); hold = damped position '
        'hold at the position where the watchdog tripped')),
    Spec('failsafe_hold_gain_vpm', 'float', 0.0, 1.0e6, lo_open=True, unit='V/m',
         default=500.0, description='plant, failsafe = hold: proportional gain of the position '
         'hold'),
    Spec('failsafe_hold_damping_vspm', 'float', 0.0, 1.0e5, unit='V s/m', default=20.0,
         label='failsafe hold damping', description=(
             'plant, failsafe = hold: velocity damping k_d of the position hold u = -k_p (y - '
             'y_trip) - k_d v; 0 = proportional only (rings after long stalls)')),
    Spec('lockstep_timeout_s', 'float', 0.0, 3600.0, lo_open=True, unit='s', default=10.0,
         description=('lockstep: end the run with an error (exit 1) when a sample stalls this '
                      'long (no command from the controller, or no state from the plant)')),
    Spec('max_rtf', 'float', 0.0, 1000.0, default=0.0, description=(
        'lockstep: at most this many simulated seconds per wall second (e.g. 1.0 so that an '
        'outside `ros2 bag record` keeps up); 0 = as fast as possible')),
    Spec('stale_after_s', 'float', 0.0, 3600.0, lo_open=True, unit='s', default=0.5,
         description=('controller/detector: /diagnostics STALE when no state arrived for this '
                      'long while a run is on')),
    Spec('adapter.mapping_file', 'str', default='', description=(
        'adapter only: the mapping file of the driver\'s topics (e.g. '
        'config/mappings/example.yaml); required')),
    Spec('adapter.max_age_s', 'float', 0.0, 1.0, unit='s', default=0.0, description=(
        'adapter only: a driver signal older than this at a tick gives no state for that '
        'sample (no decision downstream); 0 = the mapping file\'s max_age_s')),
]}
"""Graph-node settings (not physics; every graph node declares them, all read-only)."""

DEFAULTS: Dict[str, Any] = {k: spec.default for k, spec in SPECS.items()}
"""``{dotted.name: default}`` of every :data:`SPECS` parameter (= config/hydro_ftc.yaml)."""

NODE_DEFAULTS: Dict[str, Any] = {k: spec.default for k, spec in NODE_SPECS.items()}
"""``{name: default}`` of the graph-node settings :data:`NODE_SPECS`."""

_UNIT_WORDS = {'s', 'kg', 'm', 'm2', 'm3', 'pa', 'mps', 'mps2', 'n', 'nspm', 'hz', 'v',
               'radps', 'apv', 'spm', 'm3ps', 'vpm', 'us'}


def spec_of(key: str) -> Spec:
    """The declaration of ``key`` (:data:`SPECS` or :data:`NODE_SPECS`); KeyError if none."""
    spec = SPECS.get(key) or NODE_SPECS.get(key)
    if spec is None:
        raise KeyError(key)
    return spec


def display_name(key: str, unit: bool = True) -> str:
    """Readable name of a parameter for reports, e.g. ``detector.persistence_s`` ->
    ``'detector persistence (s)'``, ``fault.ct`` -> ``'fault leak coefficient C_t
    (m^3/(s*sqrt(Pa)))'``.

    The declared ``label``, else the key's words without the unit suffix (``plant.fe_step_t_s``
    -> ``'plant fe step t'``), followed by the unit in parentheses (``unit=False``: without).
    An undeclared key is returned unchanged.
    """
    spec = SPECS.get(key) or NODE_SPECS.get(key)
    if spec is None:
        return key
    label = spec.label
    if not label:
        group, _, leaf = key.rpartition('.')
        words = leaf.split('_')
        while len(words) > 1 and words[-1] in _UNIT_WORDS:
            words.pop()
        label = ' '.join(([group] if group else []) + words)
    return f'{label} ({spec.unit})' if unit and spec.unit else label


def did_you_mean(key: Any, names: Optional[Iterable[str]] = None) -> str:
    """``"; did you mean 'x'?"`` for an unknown parameter name, or ``''`` if nothing is close.

    The one hint of every unknown-key error (scenario files, ``--set``, campaign specs, node
    parameter files and ``-p``). ``names`` defaults to :data:`SPECS`. A candidate with the
    same last component (``plnt.m_kg`` -> ``plant.m_kg``) wins, else the closest by
    ``difflib`` (ratio >= 0.75, case-insensitive: ``fault.cT`` -> ``fault.ct``).
    """
    if not isinstance(key, str):
        return ''
    candidates = list(SPECS if names is None else names)
    leaf = key.split('.')[-1]
    close = [k for k in candidates if k.split('.')[-1] == leaf]
    if not close:
        lower = {k.lower(): k for k in candidates}
        close = [lower[m] for m in difflib.get_close_matches(key.lower(), list(lower), n=1,
                                                             cutoff=0.75)]
    return f'; did you mean {close[0]!r}?' if close else ''


DECLARED: Any = object()
"""Placeholder default of a dataclass field; :func:`_declared` replaces it by the declared
default (typed ``Any`` so that the type checker accepts ``x: float = DECLARED``)."""

_C = TypeVar('_C', bound=type)


def _declared(group: str) -> Callable[[_C], _C]:
    """Class decorator (below ``@dataclass``): check the class's fields against the
    declaration of ``group`` (same names, same order, same types) and set each field's default
    to the declared one. Raises TypeError at import when they disagree."""
    def apply(cls: _C) -> _C:
        keys = [k.split('.', 1)[1] for k in SPECS if k.split('.', 1)[0] == group]
        annotations = dict(cls.__dict__.get('__annotations__', {}))
        if list(annotations) != keys:
            raise TypeError(f'{cls.__name__}: fields {list(annotations)} differ from the '
                            f'declared {group}.* keys {keys} (SPECS order)')
        for leaf, annotation in annotations.items():
            spec = SPECS[f'{group}.{leaf}']
            if annotation not in (spec.kind, KIND_TYPES[spec.kind]):
                raise TypeError(f'{cls.__name__}.{leaf}: annotated {annotation!r}, declared '
                                f'{spec.kind}')
            setattr(cls, leaf, spec.default)
        return cls
    return apply


def package_root() -> Path:
    """Directory holding ``config/`` (source tree, or the ament share dir when installed)."""
    here = Path(__file__).resolve().parent.parent  # the hydro_ftc package directory
    for cand in (here.parent, here.parent.parent.parent.parent / 'share' / 'hydro_ftc'):
        if (cand / 'config' / 'hydro_ftc.yaml').is_file():
            return cand
    env = os.environ.get('HYDRO_FTC_SHARE')
    if env and (Path(env) / 'config' / 'hydro_ftc.yaml').is_file():
        return Path(env)
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        cand = Path(prefix) / 'share' / 'hydro_ftc'
        if (cand / 'config' / 'hydro_ftc.yaml').is_file():
            return cand
    raise FileNotFoundError('cannot find hydro_ftc config/hydro_ftc.yaml (set HYDRO_FTC_SHARE)')


def defaults_file() -> Path:
    """Path of the defaults file ``config/hydro_ftc.yaml`` (Tables 1-3)."""
    return package_root() / 'config' / 'hydro_ftc.yaml'


def flatten_parameters(tree: Mapping, prefix: str = '',
                       source: str = '<parameters>') -> Dict[str, Any]:
    """``{'a': {'b': 1}}`` -> ``{'a.b': 1}``; a name given twice (``a.b`` and ``a: {b:}``) is
    a :class:`ParameterError`."""
    out = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        sub = (flatten_parameters(value, name + '.', source) if isinstance(value, dict)
               else {name: value})
        for k, v in sub.items():
            if k in out:
                raise ParameterError(f'{source}: key {_key(k)} is given twice')
            out[k] = v
    return out


def read_ros_parameters(path: Union[str, Path]) -> Dict[str, Any]:
    """Flat ``{dotted.name: value}`` of the ``/**`` (or any node) ``ros__parameters`` block.

    Blocks for several node names are merged in file order; ``/**`` first.
    """
    path = Path(path)
    doc = load_yaml_file(path)
    if doc is None:
        raise ParameterError(f'{path}: file is empty; expected a mapping of node names to '
                             f'ros__parameters, e.g. "/**: {{ros__parameters: {{...}}}}"')
    if not isinstance(doc, dict):
        raise ParameterError(f'{path}: expected a mapping of node names to ros__parameters, '
                             f'found a {type(doc).__name__}')
    flat = {}
    for node, block in sorted(doc.items(), key=lambda kv: kv[0] != '/**'):
        if not isinstance(block, dict) or 'ros__parameters' not in block:
            raise ParameterError(f'{path}: key {_key(node)} has no ros__parameters mapping')
        params = block['ros__parameters']
        if not isinstance(params, dict):
            raise ParameterError(f'{path}: {_key(node)}.ros__parameters is not a mapping')
        flat.update(flatten_parameters(params, source=f'{path}: {_key(node)}.ros__parameters'))
    return flat


SCENARIO_SUFFIXES = ('.yaml', '.yml')
"""The name endings of a scenario file that another file refers to (a spec's ``base``)."""


def check_scenario_file(path: Union[str, Path]) -> Dict[str, Any]:
    """The flat values of the scenario file ``path`` that another file names (a campaign
    spec's ``base``), each checked against its declaration; else a :class:`ParameterError`.

    The path must end in ``.yaml``/``.yml`` (a file such as ``/etc/shadow`` is refused unread)
    and be a regular file within the size limit that holds a ``ros__parameters`` mapping of
    declared keys only (:func:`read_ros_parameters`); no error quotes its content. The
    cross-field rules are checked with the whole scenario (:func:`load_scenario`).
    """
    path = Path(path)
    if path.suffix not in SCENARIO_SUFFIXES:
        raise ParameterError(f'{path}: not a scenario file: the name must end in '
                             f'{" or ".join(SCENARIO_SUFFIXES)}')
    values = read_ros_parameters(path)
    for key, value in values.items():
        if key not in SPECS:
            raise ParameterError(f'{path}: key {_key(key)} is not a hydro_ftc parameter'
                                 f'{did_you_mean(key)}')
        SPECS[key].check(value, str(path))
    return values


def _group_dataclass(group: str, values: Mapping[str, Any]) -> Any:
    cls = GROUP_CLASSES[group]
    kwargs = {f.name: values[f'{group}.{f.name}'] for f in fields(cls)}
    return cls(**kwargs)


@dataclass(frozen=True)
@_declared('plant')
class PlantParams:
    """Plant parameters (Table 1, eqs (1)-(12)) in SI units."""

    m_kg: float = DECLARED
    a1_m2: float = DECLARED
    a2_m2: float = DECLARED
    b_nspm: float = DECLARED
    fc_n: float = DECLARED
    fs_n: float = DECLARED
    stribeck_velocity_mps: float = DECLARED
    stribeck_sigma: float = DECLARED
    friction_reg_mps: float = DECLARED
    beta_e_pa: float = DECLARED
    v01_m3: float = DECLARED
    v02_m3: float = DECLARED
    cl_m3ps_pa: float = DECLARED
    kq: float = DECLARED
    ps_pa: float = DECLARED
    pr_pa: float = DECLARED
    ki_apv: float = DECLARED
    omega_v_radps: float = DECLARED
    zeta_v: float = DECLARED
    tau_v_s: float = DECLARED
    valve_model: str = DECLARED
    u_max_v: float = DECLARED
    y_min_m: float = DECLARED
    y_max_m: float = DECLARED
    y0_m: float = DECLARED
    v0_mps: float = DECLARED
    p1_0_pa: float = DECLARED
    p2_0_pa: float = DECLARED
    fe_n: float = DECLARED
    fe_amp_n: float = DECLARED
    fe_freq_hz: float = DECLARED
    fe_step_n: float = DECLARED
    fe_step_t_s: float = DECLARED
    friction_model: str = DECLARED
    karnopp_velocity_mps: float = DECLARED
    orifice_reg_pa: float = DECLARED
    substeps: int = DECLARED


@dataclass(frozen=True)
@_declared('fault')
class FaultParams:
    """The fault: internal leakage (Table 3, C_t of (11)) and the other fault classes of
    issue 17 (:mod:`hydro_ftc.core.plant`), all with the onset profile (12) of mu and T_f."""

    ct: float = DECLARED
    mu: float = DECLARED
    t_f_s: float = DECLARED
    ext_leak_a_ct: float = DECLARED
    ext_leak_b_ct: float = DECLARED
    supply_drop_pa: float = DECLARED
    p1_bias_pa: float = DECLARED
    p2_bias_pa: float = DECLARED
    friction_scale: float = DECLARED
    valve_gain_scale: float = DECLARED


@dataclass(frozen=True)
@_declared('design')
class DesignParams:
    """Design-model and controller parameters (Table 2 and Section 4)."""

    a_f_n: float = DECLARED
    sf_shape: str = DECLARED
    sf_slope_spm: float = DECLARED
    k1: float = DECLARED
    k2s1: float = DECLARED
    delta_d_n: float = DECLARED
    eps2: float = DECLARED
    k3s1: float = DECLARED
    delta_q: float = DECLARED
    eps3: float = DECLARED
    theta_min: float = DECLARED
    theta_max: float = DECLARED
    gamma: float = DECLARED
    acceleration: str = DECLARED
    adapt_when_saturated: bool = DECLARED
    controller: str = DECLARED
    adapt_on: str = DECLARED


@dataclass(frozen=True)
@_declared('detector')
class DetectorParams:
    """Detection rule options around (45)."""

    persistence_s: float = DECLARED
    latch: bool = DECLARED
    warn_ratio: float = DECLARED
    gap_holdoff_s: float = DECLARED


@dataclass(frozen=True)
@_declared('isolation')
class IsolationParams:
    """Tuning of the isolation stage (:mod:`hydro_ftc.core.isolation`, docs/isolation.md), in
    physical units."""

    filter_tau_s: float = DECLARED
    window_s: float = DECLARED
    warmup_s: float = DECLARED
    persistence_s: float = DECLARED
    min_flow_lpm: float = DECLARED
    min_explained: float = DECLARED
    min_rss_ratio: float = DECLARED
    min_force_offset_n: float = DECLARED
    min_bias_fit: float = DECLARED
    min_excitation_n: float = DECLARED
    min_unknown_flow_lpm: float = DECLARED
    min_friction_change: float = DECLARED
    unknown_persistence_s: float = DECLARED
    change_window_s: float = DECLARED
    change_ratio: float = DECLARED
    min_data_s: float = DECLARED
    cavitation_margin_pa: float = DECLARED
    coulomb_velocity_mps: float = DECLARED


@dataclass(frozen=True)
@_declared('trajectory')
class TrajectoryParams:
    """Reference trajectory x_1d(t)."""

    kind: str = DECLARED
    ramp_velocity_mps: float = DECLARED
    ramp_duration_s: float = DECLARED
    hold_s: float = DECLARED
    sine_amplitude: float = DECLARED
    frequency_hz: float = DECLARED


@dataclass(frozen=True)
@_declared('sensor')
class SensorParams:
    """Measurement model (all off by default: the paper's perfect measurements)."""

    seed: int = DECLARED
    noise_y_m: float = DECLARED
    noise_v_mps: float = DECLARED
    noise_a_mps2: float = DECLARED
    noise_p1_pa: float = DECLARED
    noise_p2_pa: float = DECLARED
    quant_y_m: float = DECLARED
    quant_p1_pa: float = DECLARED
    quant_p2_pa: float = DECLARED
    bias_y_m: float = DECLARED
    bias_v_mps: float = DECLARED
    bias_a_mps2: float = DECLARED
    bias_p1_pa: float = DECLARED
    bias_p2_pa: float = DECLARED
    velocity: str = DECLARED
    filter_cutoff_hz: float = DECLARED


@dataclass(frozen=True)
@_declared('mismatch')
class MismatchParams:
    """Relative errors of the design model against the plant (0 = the nominal model)."""

    beta_e: float = DECLARED
    m: float = DECLARED
    b: float = DECLARED
    cl: float = DECLARED
    v0: float = DECLARED
    kq: float = DECLARED


@dataclass(frozen=True)
@_declared('sim')
class SimParams:
    """A run: duration and control period."""

    duration_s: float = DECLARED
    control_period_s: float = DECLARED


GROUP_CLASSES = {'plant': PlantParams, 'fault': FaultParams, 'design': DesignParams,
                 'detector': DetectorParams, 'isolation': IsolationParams,
                 'trajectory': TrajectoryParams,
                 'sensor': SensorParams, 'mismatch': MismatchParams, 'sim': SimParams}


@dataclass(frozen=True)
class Scenario:
    """All parameters of one run, validated."""

    plant: PlantParams
    fault: FaultParams
    design: DesignParams
    detector: DetectorParams
    trajectory: TrajectoryParams
    sim: SimParams
    sensor: SensorParams = SensorParams()
    mismatch: MismatchParams = MismatchParams()
    isolation: IsolationParams = IsolationParams()
    name: str = ''
    source: str = ''

    def flat(self) -> Dict[str, Any]:
        """``{dotted.name: value}`` of every parameter (the ROS parameter set of the run)."""
        out = {}
        for group in GROUPS:
            obj = getattr(self, group)
            for f in fields(obj):
                out[f'{group}.{f.name}'] = getattr(obj, f.name)
        return out

    @property
    def n_samples(self) -> int:
        """Number of control samples k = 0 .. n-1 in the run."""
        return int(round(self.sim.duration_s / self.sim.control_period_s))


def check_relations(v: Mapping[str, Any], source: str) -> None:
    """Cross-field rules on a complete flat dict; ``source`` names where the values came from.

    Raises :class:`ParameterError` naming the key and the rule.
    """
    def fail(key: str, msg: str) -> NoReturn:
        raise ParameterError(f'{source}: key {key!r}: {msg}')

    if v['plant.fs_n'] < v['plant.fc_n']:
        fail('plant.fs_n',
             f"value {v['plant.fs_n']!r} must be >= plant.fc_n = {v['plant.fc_n']!r}")
    if v['plant.pr_pa'] >= v['plant.ps_pa']:
        fail('plant.pr_pa',
             f"value {v['plant.pr_pa']!r} must be < plant.ps_pa = {v['plant.ps_pa']!r}")
    for key in ('plant.p1_0_pa', 'plant.p2_0_pa'):
        if not v['plant.pr_pa'] <= v[key] <= v['plant.ps_pa']:
            fail(key, f"value {v[key]!r} outside [P_r, P_s] = [{v['plant.pr_pa']!r}, "
                      f"{v['plant.ps_pa']!r}] Pa")
    if v['plant.v01_m3'] + v['plant.a1_m2'] * v['plant.y_min_m'] <= 0:
        fail('plant.v01_m3',
             f"value {v['plant.v01_m3']!r} must exceed A1*|y_min| = "
             f"{v['plant.a1_m2'] * -v['plant.y_min_m']!r} m^3 (V1 > 0 on the stroke)")
    if v['plant.v02_m3'] - v['plant.a2_m2'] * v['plant.y_max_m'] <= 0:
        fail('plant.v02_m3',
             f"value {v['plant.v02_m3']!r} must exceed A2*y_max = "
             f"{v['plant.a2_m2'] * v['plant.y_max_m']!r} m^3 (V2 > 0 on the stroke)")
    if not v['plant.y_min_m'] <= v['plant.y0_m'] <= v['plant.y_max_m']:
        fail('plant.y0_m', f"value {v['plant.y0_m']!r} outside the stroke "
                           f"[{v['plant.y_min_m']!r}, {v['plant.y_max_m']!r}] m")
    if v['fault.supply_drop_pa'] >= v['plant.ps_pa'] - v['plant.pr_pa']:
        fail('fault.supply_drop_pa', f"value {v['fault.supply_drop_pa']!r} must be < "
                                     f"P_s - P_r = {v['plant.ps_pa'] - v['plant.pr_pa']!r} Pa")
    if v['design.theta_min'] > v['design.theta_max']:
        fail('design.theta_min', f"value {v['design.theta_min']!r} must be <= design.theta_max "
                                 f"= {v['design.theta_max']!r}")
    if v['sim.control_period_s'] > v['sim.duration_s']:
        fail('sim.control_period_s', 'must not exceed sim.duration_s')


def validate(values: Mapping[str, Any], source: str = '<parameters>') -> Dict[str, Any]:
    """Validate a flat dict holding every key of :data:`SPECS`; return the converted dict.

    Unknown keys and missing keys are errors (a typo must not be silently ignored).
    """
    out = {}
    for key in values:
        if key not in SPECS:
            raise ParameterError(f'{source}: key {_key(key)} is not a hydro_ftc parameter'
                                 f'{did_you_mean(key)}')
    for key, spec in SPECS.items():
        if key not in values:
            raise ParameterError(f'{source}: key {key!r} is missing (allowed range '
                                 f'{spec.range_text()})')
        out[key] = spec.check(values[key], source)
    check_relations(out, source)
    return out


def scenario_from_values(values: Mapping[str, Any], name: str = '',
                         source: str = '<parameters>') -> Scenario:
    """Build a :class:`Scenario` from a complete flat dict (validated here)."""
    checked = validate(values, source)
    groups = {g: _group_dataclass(g, checked) for g in GROUPS}
    return Scenario(name=name, source=source, **groups)


def load_scenario(path: Union[str, Path, None] = None,
                  overrides: Optional[Mapping[str, Any]] = None) -> Scenario:
    """Defaults (``config/hydro_ftc.yaml``) + the scenario file ``path`` + ``overrides``.

    ``overrides`` is a flat ``{dotted.name: value}`` (e.g. from ``--set``). Every value is
    validated; an error names the file that supplied the bad value.
    """
    dfile = defaults_file()
    values = read_ros_parameters(dfile)
    origin = {k: str(dfile) for k in values}
    name = 'defaults'
    if path is not None:
        path = Path(path)
        scen = read_ros_parameters(path)
        values.update(scen)
        origin.update({k: str(path) for k in scen})
        name = path.stem
    if overrides:
        values.update(overrides)
        origin.update({k: '--set' for k in overrides})
    # Validate key by key so that the error names the file the value came from.
    for key, value in values.items():
        if key in SPECS:
            SPECS[key].check(value, origin[key])
    source = str(path) if path is not None else str(dfile)
    return scenario_from_values(values, name=name, source=source)


def with_overrides(scenario: Scenario, overrides: Mapping[str, Any]) -> Scenario:
    """A copy of ``scenario`` with flat overrides applied and validated."""
    values = scenario.flat()
    values.update(overrides)
    return scenario_from_values(values, name=scenario.name, source=scenario.source)


def parse_assignment(text: str) -> Tuple[str, Any]:
    """Parse ``group.key=value`` (value as a YAML scalar) into ``(key, value)``.

    The value is checked against the key's spec (type and range, not the cross-field rules,
    which need the whole scenario); every failure is a :class:`ParameterError` naming
    ``--set``, the key and the allowed range.
    """
    if '=' not in text:
        raise ParameterError(f'--set {_short(text)}: expected KEY=VALUE, e.g. fault.ct=1e-7')
    key, raw = text.split('=', 1)
    key = key.strip()
    if key not in SPECS:
        raise ParameterError(f'--set: key {_short(key)} is not a hydro_ftc parameter'
                             f'{did_you_mean(key)}')
    spec = SPECS[key]
    allowed = f'allowed: {spec.range_text()} {spec.unit}'.rstrip()
    try:
        value = yaml_load(raw)
    except yaml.YAMLError as exc:
        raise ParameterError(f'--set: key {key!r}: cannot parse value {_short(raw)} '
                             f'({yaml_reason(exc)}); {allowed}') from None
    if value is None:
        raise ParameterError(f'--set: key {key!r}: no value given; {allowed}')
    return key, spec.check(value, '--set')


# --- checks before a run -------------------------------------------------------------------

TRACE_MEMORY_FRACTION = 0.5
"""Share of ``MemAvailable`` (``/proc/meminfo``) a run's in-memory trace may take."""

TRACE_MEMORY_FALLBACK_BYTES = 4 * 2 ** 30
"""Limit used where ``/proc/meminfo`` cannot be read (4 GiB)."""


def available_memory_bytes() -> Optional[int]:
    """``MemAvailable`` of ``/proc/meminfo`` in bytes, or ``None`` if it cannot be read."""
    try:
        with open('/proc/meminfo', encoding='ascii') as fh:
            for line in fh:
                if line.startswith('MemAvailable:'):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def trace_memory_limit_bytes() -> int:
    """Bytes a run's trace may take: half of MemAvailable, or 4 GiB without /proc/meminfo."""
    avail = available_memory_bytes()
    if avail is None:
        return TRACE_MEMORY_FALLBACK_BYTES
    return int(avail * TRACE_MEMORY_FRACTION)


def check_trace_memory(scenario: Scenario, fields: int = 30, copies: int = 1,
                       limit_bytes: Optional[float] = None, source: Optional[str] = None) -> int:
    """Raise :class:`ParameterError` if ``copies`` traces of ``n_samples x fields`` float64
    would not fit in memory; call it *before* allocating.

    ``limit_bytes`` defaults to :func:`trace_memory_limit_bytes` (half of ``MemAvailable``,
    4 GiB where ``/proc/meminfo`` is unreadable). ``source`` names where sim.duration_s came
    from in the message (default: ``scenario.source``). Returns the bytes needed.
    """
    duration = scenario.sim.duration_s
    period = scenario.sim.control_period_s
    ratio = duration / period
    limit = trace_memory_limit_bytes() if limit_bytes is None else int(limit_bytes)
    per_sample = 8 * int(fields) * int(copies)
    if not math.isfinite(ratio) or ratio * per_sample > limit:
        need = f'{ratio * per_sample / 2 ** 30:.3g} GiB' if math.isfinite(ratio) else 'unbounded'
        max_s = limit / per_sample * period
        src = source or scenario.source or '<scenario>'
        raise ParameterError(
            f'{src}: key \'sim.duration_s\': value {duration!r} s at sim.control_period_s = '
            f'{period!r} s is {ratio:.4g} samples; the trace ({int(fields)} float64 per sample'
            f'{f" x {int(copies)} runs" if copies != 1 else ""}) needs {need}, more than the '
            f'{limit / 2 ** 30:.3g} GiB limit (half of MemAvailable in /proc/meminfo, or '
            f'{TRACE_MEMORY_FALLBACK_BYTES / 2 ** 30:g} GiB without it); allowed here: '
            f'sim.duration_s <= {max_s:.4g} s')
    return int(ratio * per_sample)


def scenario_warnings(scenario: Scenario) -> List[str]:
    """Human-readable warnings about a valid but probably unintended scenario (a list of str,
    empty if nothing is odd). Not errors: the run is still well defined."""
    f, d, det, sim = scenario.fault, scenario.design, scenario.detector, scenario.sim
    out = []
    if f.ct > 0 and f.t_f_s >= sim.duration_s:
        out.append(f'fault.t_f_s = {f.t_f_s:g} s is at or after the end of the run '
                   f'(sim.duration_s = {sim.duration_s:g} s): the fault C_t = {f.ct:g} never '
                   f'occurs')
    if f.ct > 0 and not d.theta_min <= f.ct <= d.theta_max:
        bound = 'design.theta_max' if f.ct > d.theta_max else 'design.theta_min'
        out.append(f'fault.ct = {f.ct:g} is outside [design.theta_min, design.theta_max] = '
                   f'[{d.theta_min:g}, {d.theta_max:g}]: with projection (22) the FTC estimate '
                   f'theta_hat cannot reach the true leak coefficient (raise {bound})')
    if det.persistence_s >= sim.duration_s:
        out.append(f'detector.persistence_s = {det.persistence_s:g} s is not shorter than the run '
                   f'(sim.duration_s = {sim.duration_s:g} s): I_m can never become 1')
    elif f.ct > 0 and f.t_f_s < sim.duration_s and det.persistence_s >= sim.duration_s - f.t_f_s:
        out.append(f'detector.persistence_s = {det.persistence_s:g} s is not shorter than the time '
                   f'left after the fault (sim.duration_s - fault.t_f_s = '
                   f'{sim.duration_s - f.t_f_s:g} s): the fault cannot be detected in the run')
    if d.controller == 'ftc' and d.gamma == 0:
        out.append('design.gamma = 0 with design.controller = ftc: theta_hat never adapts, the '
                   'FTC (47) behaves as the NRC (34)')
    n = int(round(sim.duration_s / sim.control_period_s)) if math.isfinite(
        sim.duration_s / sim.control_period_s) else 0
    if n and abs(n * sim.control_period_s - sim.duration_s) > 1e-9 * max(sim.duration_s, 1.0):
        out.append(f'sim.duration_s = {sim.duration_s:g} s is not a multiple of '
                   f'sim.control_period_s = {sim.control_period_s:g} s: the run has {n} samples '
                   f'({n * sim.control_period_s:g} s)')
    return out
