# The smallest detectable leak resolved (docs/campaigns.md, "Results"): realistic.yaml's step
# between C_t = 1e-8 (0.85 L/min, never detected) and 1.78e-8 (1.5 L/min, detected in 60-100 %)
# refined to 9 log-spaced levels, abrupt fault (mu = 10), the three sensor grades, 20 seeds:
# 3 x 10 (C_t = 0 and the 9 levels) x 20 = 600 runs of 10 s.
#   hydro-ftc campaign config/campaigns/smallest_leak.yaml --workers 2 --out out/smallest_leak
name: smallest_leak
description: C_t 1e-8 .. 1.78e-8 (0.85-1.5 L/min) x 3 sensor grades, mu = 10, 20 seeds
base: ../scenarios/case2.yaml
set:
  sim.duration_s: 10.0
  fault.t_f_s: 6.0
  fault.mu: 10.0
seed: 2014
repetitions: 20
batch_size: 16
points:
  - {label: lab, sensor.noise_y_m: 1.0e-7, sensor.quant_y_m: 1.0e-7, sensor.noise_v_mps: 1.0e-4,
     sensor.noise_a_mps2: 0.01, sensor.noise_p1_pa: 2.0e3, sensor.noise_p2_pa: 2.0e3,
     sensor.quant_p1_pa: 1.0e3, sensor.quant_p2_pa: 1.0e3}
  - {label: good, sensor.noise_y_m: 1.0e-6, sensor.quant_y_m: 1.0e-6, sensor.noise_v_mps: 1.0e-3,
     sensor.noise_a_mps2: 0.1, sensor.noise_p1_pa: 1.0e4, sensor.noise_p2_pa: 1.0e4,
     sensor.quant_p1_pa: 2.0e3, sensor.quant_p2_pa: 2.0e3}
  - {label: basic, sensor.noise_y_m: 5.0e-6, sensor.quant_y_m: 5.0e-6, sensor.noise_v_mps: 5.0e-3,
     sensor.noise_a_mps2: 0.5, sensor.noise_p1_pa: 5.0e4, sensor.noise_p2_pa: 5.0e4,
     sensor.quant_p1_pa: 1.0e4, sensor.quant_p2_pa: 1.0e4}
grid:
  fault.ct: [0.0, {logspace: [1.0e-8, 1.7782794e-8, 9]}]
figures:
  detection_within_s: 1.0
  probability: 0.95
  false_alarm_max: 0.05
  leak: max_fault_leak_flow_lpm
