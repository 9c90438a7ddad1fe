# Isolation and FTC under loads (issue 29, docs/isolation.md "Loads"): a constant external
# force F_e (plant.fe_n) of both signs up to the robust design's bound delta_d = 100 N
# (design.delta_d_n) - the load every real actuator carries - with and without each fault class
# (fault-free and the eight classes at one moderate size, abrupt and incipient), the three
# sensor grades of realistic.yaml, the realistic 1 kHz design of config/scenarios/case2.yaml,
# 10 s runs with the fault at 6 s, 2 noise seeds per point.
# 27 points x 7 loads x 2 mu x 2 = 756 runs.
#   hydro-ftc campaign config/campaigns/isolation_loads.yaml --workers 2 --out out/isolation_loads
name: isolation_loads
description: isolation under loads within delta_d - loads x classes x the three sensor grades
base: ../scenarios/case2.yaml
set:
  sim.duration_s: 10.0
  fault.t_f_s: 6.0
  fault.ct: 0.0
seed: 29
repetitions: 2
batch_size: 16
points:
  # --- lab sensors (realistic.yaml)
  - {label: "lab / fault-free", sensor.noise_y_m: 1.0e-7, sensor.quant_y_m: 1.0e-7, sensor.noise_v_mps: 1.0e-4, sensor.noise_a_mps2: 0.01, sensor.noise_p1_pa: 2.0e3, sensor.noise_p2_pa: 2.0e3, sensor.quant_p1_pa: 1.0e3, sensor.quant_p2_pa: 1.0e3}
  - {label: "lab / internal 6e-8", fault.ct: 6.0e-8, sensor.noise_y_m: 1.0e-7, sensor.quant_y_m: 1.0e-7, sensor.noise_v_mps: 1.0e-4, sensor.noise_a_mps2: 0.01, sensor.noise_p1_pa: 2.0e3, sensor.noise_p2_pa: 2.0e3, sensor.quant_p1_pa: 1.0e3, sensor.quant_p2_pa: 1.0e3}
  - {label: "lab / ext A 3e-8", fault.ext_leak_a_ct: 3.0e-8, sensor.noise_y_m: 1.0e-7, sensor.quant_y_m: 1.0e-7, sensor.noise_v_mps: 1.0e-4, sensor.noise_a_mps2: 0.01, sensor.noise_p1_pa: 2.0e3, sensor.noise_p2_pa: 2.0e3, sensor.quant_p1_pa: 1.0e3, sensor.quant_p2_pa: 1.0e3}
  - {label: "lab / ext B 6e-8", fault.ext_leak_b_ct: 6.0e-8, sensor.noise_y_m: 1.0e-7, sensor.quant_y_m: 1.0e-7, sensor.noise_v_mps: 1.0e-4, sensor.noise_a_mps2: 0.01, sensor.noise_p1_pa: 2.0e3, sensor.noise_p2_pa: 2.0e3, sensor.quant_p1_pa: 1.0e3, sensor.quant_p2_pa: 1.0e3}
  - {label: "lab / supply -1.5 MPa", fault.supply_drop_pa: 1.5e6, sensor.noise_y_m: 1.0e-7, sensor.quant_y_m: 1.0e-7, sensor.noise_v_mps: 1.0e-4, sensor.noise_a_mps2: 0.01, sensor.noise_p1_pa: 2.0e3, sensor.noise_p2_pa: 2.0e3, sensor.quant_p1_pa: 1.0e3, sensor.quant_p2_pa: 1.0e3}
  - {label: "lab / P1 bias +2e5", fault.p1_bias_pa: 2.0e5, sensor.noise_y_m: 1.0e-7, sensor.quant_y_m: 1.0e-7, sensor.noise_v_mps: 1.0e-4, sensor.noise_a_mps2: 0.01, sensor.noise_p1_pa: 2.0e3, sensor.noise_p2_pa: 2.0e3, sensor.quant_p1_pa: 1.0e3, sensor.quant_p2_pa: 1.0e3}
  - {label: "lab / P2 bias -2e5", fault.p2_bias_pa: -2.0e5, sensor.noise_y_m: 1.0e-7, sensor.quant_y_m: 1.0e-7, sensor.noise_v_mps: 1.0e-4, sensor.noise_a_mps2: 0.01, sensor.noise_p1_pa: 2.0e3, sensor.noise_p2_pa: 2.0e3, sensor.quant_p1_pa: 1.0e3, sensor.quant_p2_pa: 1.0e3}
  - {label: "lab / friction x3", fault.friction_scale: 3.0, sensor.noise_y_m: 1.0e-7, sensor.quant_y_m: 1.0e-7, sensor.noise_v_mps: 1.0e-4, sensor.noise_a_mps2: 0.01, sensor.noise_p1_pa: 2.0e3, sensor.noise_p2_pa: 2.0e3, sensor.quant_p1_pa: 1.0e3, sensor.quant_p2_pa: 1.0e3}
  - {label: "lab / valve gain 0.6", fault.valve_gain_scale: 0.6, sensor.noise_y_m: 1.0e-7, sensor.quant_y_m: 1.0e-7, sensor.noise_v_mps: 1.0e-4, sensor.noise_a_mps2: 0.01, sensor.noise_p1_pa: 2.0e3, sensor.noise_p2_pa: 2.0e3, sensor.quant_p1_pa: 1.0e3, sensor.quant_p2_pa: 1.0e3}
  # --- good sensors (realistic.yaml)
  - {label: "good / fault-free", sensor.noise_y_m: 1.0e-6, sensor.quant_y_m: 1.0e-6, sensor.noise_v_mps: 1.0e-3, sensor.noise_a_mps2: 0.1, sensor.noise_p1_pa: 1.0e4, sensor.noise_p2_pa: 1.0e4, sensor.quant_p1_pa: 2.0e3, sensor.quant_p2_pa: 2.0e3}
  - {label: "good / internal 6e-8", fault.ct: 6.0e-8, sensor.noise_y_m: 1.0e-6, sensor.quant_y_m: 1.0e-6, sensor.noise_v_mps: 1.0e-3, sensor.noise_a_mps2: 0.1, sensor.noise_p1_pa: 1.0e4, sensor.noise_p2_pa: 1.0e4, sensor.quant_p1_pa: 2.0e3, sensor.quant_p2_pa: 2.0e3}
  - {label: "good / ext A 3e-8", fault.ext_leak_a_ct: 3.0e-8, sensor.noise_y_m: 1.0e-6, sensor.quant_y_m: 1.0e-6, sensor.noise_v_mps: 1.0e-3, sensor.noise_a_mps2: 0.1, sensor.noise_p1_pa: 1.0e4, sensor.noise_p2_pa: 1.0e4, sensor.quant_p1_pa: 2.0e3, sensor.quant_p2_pa: 2.0e3}
  - {label: "good / ext B 6e-8", fault.ext_leak_b_ct: 6.0e-8, sensor.noise_y_m: 1.0e-6, sensor.quant_y_m: 1.0e-6, sensor.noise_v_mps: 1.0e-3, sensor.noise_a_mps2: 0.1, sensor.noise_p1_pa: 1.0e4, sensor.noise_p2_pa: 1.0e4, sensor.quant_p1_pa: 2.0e3, sensor.quant_p2_pa: 2.0e3}
  - {label: "good / supply -1.5 MPa", fault.supply_drop_pa: 1.5e6, sensor.noise_y_m: 1.0e-6, sensor.quant_y_m: 1.0e-6, sensor.noise_v_mps: 1.0e-3, sensor.noise_a_mps2: 0.1, sensor.noise_p1_pa: 1.0e4, sensor.noise_p2_pa: 1.0e4, sensor.quant_p1_pa: 2.0e3, sensor.quant_p2_pa: 2.0e3}
  - {label: "good / P1 bias +2e5", fault.p1_bias_pa: 2.0e5, sensor.noise_y_m: 1.0e-6, sensor.quant_y_m: 1.0e-6, sensor.noise_v_mps: 1.0e-3, sensor.noise_a_mps2: 0.1, sensor.noise_p1_pa: 1.0e4, sensor.noise_p2_pa: 1.0e4, sensor.quant_p1_pa: 2.0e3, sensor.quant_p2_pa: 2.0e3}
  - {label: "good / P2 bias -2e5", fault.p2_bias_pa: -2.0e5, sensor.noise_y_m: 1.0e-6, sensor.quant_y_m: 1.0e-6, sensor.noise_v_mps: 1.0e-3, sensor.noise_a_mps2: 0.1, sensor.noise_p1_pa: 1.0e4, sensor.noise_p2_pa: 1.0e4, sensor.quant_p1_pa: 2.0e3, sensor.quant_p2_pa: 2.0e3}
  - {label: "good / friction x3", fault.friction_scale: 3.0, sensor.noise_y_m: 1.0e-6, sensor.quant_y_m: 1.0e-6, sensor.noise_v_mps: 1.0e-3, sensor.noise_a_mps2: 0.1, sensor.noise_p1_pa: 1.0e4, sensor.noise_p2_pa: 1.0e4, sensor.quant_p1_pa: 2.0e3, sensor.quant_p2_pa: 2.0e3}
  - {label: "good / valve gain 0.6", fault.valve_gain_scale: 0.6, sensor.noise_y_m: 1.0e-6, sensor.quant_y_m: 1.0e-6, sensor.noise_v_mps: 1.0e-3, sensor.noise_a_mps2: 0.1, sensor.noise_p1_pa: 1.0e4, sensor.noise_p2_pa: 1.0e4, sensor.quant_p1_pa: 2.0e3, sensor.quant_p2_pa: 2.0e3}
  # --- basic sensors (realistic.yaml)
  - {label: "basic / fault-free", sensor.noise_y_m: 5.0e-6, sensor.quant_y_m: 5.0e-6, sensor.noise_v_mps: 5.0e-3, sensor.noise_a_mps2: 0.5, sensor.noise_p1_pa: 5.0e4, sensor.noise_p2_pa: 5.0e4, sensor.quant_p1_pa: 1.0e4, sensor.quant_p2_pa: 1.0e4}
  - {label: "basic / internal 6e-8", fault.ct: 6.0e-8, sensor.noise_y_m: 5.0e-6, sensor.quant_y_m: 5.0e-6, sensor.noise_v_mps: 5.0e-3, sensor.noise_a_mps2: 0.5, sensor.noise_p1_pa: 5.0e4, sensor.noise_p2_pa: 5.0e4, sensor.quant_p1_pa: 1.0e4, sensor.quant_p2_pa: 1.0e4}
  - {label: "basic / ext A 3e-8", fault.ext_leak_a_ct: 3.0e-8, sensor.noise_y_m: 5.0e-6, sensor.quant_y_m: 5.0e-6, sensor.noise_v_mps: 5.0e-3, sensor.noise_a_mps2: 0.5, sensor.noise_p1_pa: 5.0e4, sensor.noise_p2_pa: 5.0e4, sensor.quant_p1_pa: 1.0e4, sensor.quant_p2_pa: 1.0e4}
  - {label: "basic / ext B 6e-8", fault.ext_leak_b_ct: 6.0e-8, sensor.noise_y_m: 5.0e-6, sensor.quant_y_m: 5.0e-6, sensor.noise_v_mps: 5.0e-3, sensor.noise_a_mps2: 0.5, sensor.noise_p1_pa: 5.0e4, sensor.noise_p2_pa: 5.0e4, sensor.quant_p1_pa: 1.0e4, sensor.quant_p2_pa: 1.0e4}
  - {label: "basic / supply -1.5 MPa", fault.supply_drop_pa: 1.5e6, sensor.noise_y_m: 5.0e-6, sensor.quant_y_m: 5.0e-6, sensor.noise_v_mps: 5.0e-3, sensor.noise_a_mps2: 0.5, sensor.noise_p1_pa: 5.0e4, sensor.noise_p2_pa: 5.0e4, sensor.quant_p1_pa: 1.0e4, sensor.quant_p2_pa: 1.0e4}
  - {label: "basic / P1 bias +2e5", fault.p1_bias_pa: 2.0e5, sensor.noise_y_m: 5.0e-6, sensor.quant_y_m: 5.0e-6, sensor.noise_v_mps: 5.0e-3, sensor.noise_a_mps2: 0.5, sensor.noise_p1_pa: 5.0e4, sensor.noise_p2_pa: 5.0e4, sensor.quant_p1_pa: 1.0e4, sensor.quant_p2_pa: 1.0e4}
  - {label: "basic / P2 bias -2e5", fault.p2_bias_pa: -2.0e5, sensor.noise_y_m: 5.0e-6, sensor.quant_y_m: 5.0e-6, sensor.noise_v_mps: 5.0e-3, sensor.noise_a_mps2: 0.5, sensor.noise_p1_pa: 5.0e4, sensor.noise_p2_pa: 5.0e4, sensor.quant_p1_pa: 1.0e4, sensor.quant_p2_pa: 1.0e4}
  - {label: "basic / friction x3", fault.friction_scale: 3.0, sensor.noise_y_m: 5.0e-6, sensor.quant_y_m: 5.0e-6, sensor.noise_v_mps: 5.0e-3, sensor.noise_a_mps2: 0.5, sensor.noise_p1_pa: 5.0e4, sensor.noise_p2_pa: 5.0e4, sensor.quant_p1_pa: 1.0e4, sensor.quant_p2_pa: 1.0e4}
  - {label: "basic / valve gain 0.6", fault.valve_gain_scale: 0.6, sensor.noise_y_m: 5.0e-6, sensor.quant_y_m: 5.0e-6, sensor.noise_v_mps: 5.0e-3, sensor.noise_a_mps2: 0.5, sensor.noise_p1_pa: 5.0e4, sensor.noise_p2_pa: 5.0e4, sensor.quant_p1_pa: 1.0e4, sensor.quant_p2_pa: 1.0e4}
grid:
  plant.fe_n: [-100.0, -60.0, -20.0, 0.0, 30.0, 70.0, 100.0]
  fault.mu: [0.5, 10.0]
figures:
  detection_within_s: 1.0
  probability: 0.95
  false_alarm_max: 0.05
