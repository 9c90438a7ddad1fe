# hydro_ftc defaults: the paper's Tables 1-3 (Yao et al. 2014), SI units.
# ROS 2 parameter file: the /** block applies to every node (plant, controller, detector,
# recorder), so the physical and design parameters are defined once and cannot disagree.
# Scenario files in config/scenarios/ override a subset in the same form.
/**:
  ros__parameters:
    plant:                        # Table 1 (simulation plant, Section 4: eqs (1)-(8), (10))
      m_kg: 40.0
      a1_m2: 1.92e-4              # Table 1 lists A1 = A2 (double-rod special case)
      a2_m2: 1.92e-4
      b_nspm: 45.0
      fc_n: 52.0
      fs_n: 78.0
      stribeck_velocity_mps: 0.013
      stribeck_sigma: 2.0
      friction_reg_mps: 1.0e-3    # sgn(v) -> tanh(v/1 mm/s): no chatter at standstill
      beta_e_pa: 2.0e8
      v01_m3: 1.76e-4
      v02_m3: 1.76e-4
      cl_m3ps_pa: 8.9e-12         # Table 1 "C_i": the normal leakage coefficient C_l (5)
      kq: 9.92e-6                 # m^3/(s*A*sqrt(Pa)) (Table 1 unit m^4/(s*A*sqrt(N)))
      ps_pa: 7.0e6
      pr_pa: 0.0
      ki_apv: 4.0e-3
      omega_v_radps: 628.0
      zeta_v: 0.7
      tau_v_s: 0.0016             # only for valve_model: first_order (9)
      valve_model: second_order   # the paper's simulation plant (10)
      u_max_v: 10.0
      y_min_m: -0.5
      y_max_m: 0.5
      y0_m: 0.0
      v0_mps: 0.0
      p1_0_pa: 3.5e6
      p2_0_pa: 3.5e6
      fe_n: 0.0
      fe_amp_n: 0.0
      fe_freq_hz: 0.0
      fe_step_n: 0.0              # a load step of fe_step_n from fe_step_t_s on
      fe_step_t_s: 0.0
      friction_model: stribeck    # or karnopp (stick-slip band, no tanh regularisation)
      karnopp_velocity_mps: 1.0e-4
      orifice_reg_pa: 1.0e4       # sqrt regularisation width (docs/convergence.md)
      substeps: 2                 # RK4 substeps per 1 ms period (docs/convergence.md)
    fault:                        # Table 3 (first row is C_t); ct = 0 means no fault
      ct: 0.0
      mu: 10.0
      t_f_s: 6.0
      ext_leak_a_ct: 0.0          # other fault classes (issue 17, docs/isolation.md), all
      ext_leak_b_ct: 0.0          # with the onset profile (12) of mu and t_f_s; defaults = off
      supply_drop_pa: 0.0
      p1_bias_pa: 0.0
      p2_bias_pa: 0.0
      friction_scale: 1.0
      valve_gain_scale: 1.0
    design:                       # Table 2 and Section 4
      a_f_n: 52.0
      sf_shape: atan
      sf_slope_spm: 900.0
      k1: 10.0
      k2s1: 2000.0
      delta_d_n: 100.0
      eps2: 1.0
      k3s1: 50.0
      delta_q: 7200.0
      eps3: 1.0e5
      theta_min: 0.0
      theta_max: 6.0e-7
      gamma: 1.0e-21
      acceleration: measured      # (33): the paper assumes the acceleration is available
      adapt_when_saturated: true  # (47) as written; false = anti-windup (docs/reproduction.md)
      controller: ftc
      adapt_on: internal_leak     # (47) only for an isolated internal leak (docs/isolation.md); detection = the paper
    detector:
      persistence_s: 0.0          # (45) as written: instantaneous
      latch: true
      warn_ratio: 0.8
      gap_holdoff_s: 0.1          # no decision for 0.1 s after a gap in the samples (a stall)
    isolation:                    # fault isolation (issue 17, docs/isolation.md); read-only in a graph
      filter_tau_s: 0.02          # state-variable filter of every residual signal
      window_s: 1.0               # memory of the weighted least-squares sums
      warmup_s: 0.5
      persistence_s: 0.2          # a candidate holds this long before it is the decision
      min_flow_lpm: 0.5           # RMS flow of a flow class
      min_explained: 0.5          # share of the continuity residual energy explained
      min_rss_ratio: 3.0          # likelihood ratio best / runner-up
      min_force_offset_n: 12.0    # |c0|: 6.3e4 Pa on A1
      min_bias_fit: 0.3           # predicted bias signature explains this share of the flows
      min_excitation_n: 20.0      # RMS variation of B v + A_f sgn(v) for the force fit
      min_unknown_flow_lpm: 1.0   # unexplained continuity residual -> unknown
      min_friction_change: 0.4    # |c1|: friction scale outside [0.6, 1.4]
      unknown_persistence_s: 1.0
      change_window_s: 0.05       # change-point test: short-term energy
      change_ratio: 4.0
      min_data_s: 0.3             # data since a restart before a new decision
      cavitation_margin_pa: 1.0e5 # chamber within this of P_r or P_s: not in the fit
      coulomb_velocity_mps: 1.0e-3  # sgn(v) ~ tanh(v / this) in the friction regressor
    trajectory:
      kind: paper
      ramp_velocity_mps: 0.1
      ramp_duration_s: 1.0
      hold_s: 1.0
      sine_amplitude: 0.2         # Section 4: atan(0.2 sin(2 pi f t)) (1 - exp(-0.1 t^3))
      frequency_hz: 1.0
    sensor:                       # measurement model: off = the paper's perfect sensors
      seed: 0
      noise_y_m: 0.0
      noise_v_mps: 0.0
      noise_a_mps2: 0.0
      noise_p1_pa: 0.0
      noise_p2_pa: 0.0
      quant_y_m: 0.0
      quant_p1_pa: 0.0
      quant_p2_pa: 0.0
      bias_y_m: 0.0
      bias_v_mps: 0.0
      bias_a_mps2: 0.0
      bias_p1_pa: 0.0
      bias_p2_pa: 0.0
      velocity: measured          # or estimated from the measured position
      filter_cutoff_hz: 200.0
    mismatch:                     # design model = plant * (1 + x): 0 = nominal
      beta_e: 0.0
      m: 0.0
      b: 0.0
      cl: 0.0
      v0: 0.0
      kq: 0.0
    sim:
      duration_s: 30.0
      control_period_s: 0.001     # 1 kHz
