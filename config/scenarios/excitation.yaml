# Scenario excitation (issue 31, docs/identification.md): how to record a bag to identify
# your actuator from. Fault-free, 60 s of the paper's trajectory at 1 kHz: the velocity
# sweeps +-1.26 m/s and reverses every 0.5 s (friction: B against f_c), the acceleration
# reaches 8 m/s^2 (the mass), the chamber pressures swing over most of [P_r, P_s] (beta_e,
# C_l) and the valve opens both ways (k_q). Record y, v (if you have it), P1, P2 and the valve
# command u; then: hydro-ftc identify BAG --map MAP.yaml --params THIS --out id.yaml
# The design and detector settings are case2's (the realistic 1 kHz remedies,
# docs/remedies.md); identify writes them into id.yaml with the identified model.
/**:
  ros__parameters:
    fault:
      ct: 0.0
    design:
      sf_slope_spm: 20.0          # S_f = atan(20 v) (docs/remedies.md)
      eps2: 1.0e5
    detector:
      persistence_s: 0.005
    sim:
      duration_s: 60.0
