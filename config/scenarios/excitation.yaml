# Scenario excitation (issue 31, docs/identification.md): how to record a bag to identify
# your actuator from. Fault-free, 60 s of the paper's trajectory at 1 kHz with a sharp S_f:
# the velocity sweeps +-1.26 m/s and reverses every 0.5 s (friction: B against A_f), the
# acceleration reaches 8 m/s^2 (the mass), the chamber pressures swing over most of
# [P_r, P_s] (beta_e, C_l) and the valve opens both ways (k_q). Record y, v (if you have it),
# P1, P2 and the valve command u; then: hydro-ftc identify BAG --map MAP.yaml --out id.yaml
/**:
  ros__parameters:
    fault:
      ct: 0.0
    design:
      sf_slope_spm: 900.0         # Table 2's S_f = atan(900 v): the identified A_f is its
                                  # amplitude (keep the same S_f in the detector's design)
    sim:
      duration_s: 60.0
