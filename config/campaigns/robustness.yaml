# Robustness of detection and FTC (docs/campaigns.md, "Robustness"): good industrial sensors,
# the realistic 1 kHz design of config/scenarios/case2.yaml, and one departure from the
# nominal conditions per point - design-model mismatch, a load step, velocity estimated from
# the encoder instead of measured, Karnopp stick-slip friction - for no fault, a 2.7 L/min
# and a Case-2-size leak (C_t 3.2e-8, 1e-7; mu 2), NRC and FTC, 10 noise seeds.
# 9 x 3 x 2 x 10 = 540 runs of 10 s.
#   hydro-ftc campaign config/campaigns/robustness.yaml --workers 2 --out out/robustness
name: robustness
description: mismatch, load step, estimated velocity, Karnopp friction x C_t x NRC/FTC
base: ../scenarios/case2.yaml
set:
  sim.duration_s: 10.0
  fault.t_f_s: 6.0
  fault.mu: 2.0
  sensor.noise_y_m: 1.0e-6
  sensor.quant_y_m: 1.0e-6
  sensor.noise_v_mps: 1.0e-3
  sensor.noise_a_mps2: 0.1
  sensor.noise_p1_pa: 1.0e4
  sensor.noise_p2_pa: 1.0e4
  sensor.quant_p1_pa: 2.0e3
  sensor.quant_p2_pa: 2.0e3
seed: 2014
repetitions: 10
batch_size: 16
points:
  - {label: nominal}
  - {label: beta_e +20 %, mismatch.beta_e: 0.2}
  - {label: beta_e -20 %, mismatch.beta_e: -0.2}
  - {label: m +20 %, mismatch.m: 0.2}
  - {label: C_l x2, mismatch.cl: 1.0}
  - {label: V0 +10 %, mismatch.v0: 0.1}
  - {label: load step 500 N at 3 s, plant.fe_step_n: 500.0, plant.fe_step_t_s: 3.0}
  - {label: v and a estimated, sensor.velocity: estimated}
  - {label: Karnopp friction, plant.friction_model: karnopp}
grid:
  fault.ct: [0.0, 3.2e-8, 1.0e-7]
  design.controller: [nrc, ftc]
figures:
  detection_within_s: 1.0
  probability: 0.95
  false_alarm_max: 0.05
  leak: max_fault_leak_flow_lpm
