# Detection performance with realistic sensors at 1 kHz (docs/campaigns.md, "Results"):
# three sensor grades x C_t (0 and 13 log-spaced values, far below Case 3 to above Case 1)
# x mu x 20 noise seeds, 10 s runs (fault at 6 s), FTC, the realistic 1 kHz design of
# config/scenarios/case2.yaml. 3 x 14 x 3 x 20 = 2520 runs = 25,200 scenario-seconds.
#   hydro-ftc campaign config/campaigns/realistic.yaml --workers 2 --out out/realistic
name: realistic
description: sensor grades x C_t x mu, 20 noise seeds per point
base: ../scenarios/case2.yaml
set:
  sim.duration_s: 10.0
  fault.t_f_s: 6.0
seed: 2014
repetitions: 20
batch_size: 16
points:
  # lab: 0.1 um encoder, 2 kPa pressure noise (0.01 % of 20 MPa), 1 kPa ADC step
  - {label: lab, sensor.noise_y_m: 1.0e-7, sensor.quant_y_m: 1.0e-7, sensor.noise_v_mps: 1.0e-4,
     sensor.noise_a_mps2: 0.01, sensor.noise_p1_pa: 2.0e3, sensor.noise_p2_pa: 2.0e3,
     sensor.quant_p1_pa: 1.0e3, sensor.quant_p2_pa: 1.0e3}
  # good industrial: 1 um encoder, 10 kPa noise (0.05 % FS), 2 kPa step
  - {label: good, sensor.noise_y_m: 1.0e-6, sensor.quant_y_m: 1.0e-6, sensor.noise_v_mps: 1.0e-3,
     sensor.noise_a_mps2: 0.1, sensor.noise_p1_pa: 1.0e4, sensor.noise_p2_pa: 1.0e4,
     sensor.quant_p1_pa: 2.0e3, sensor.quant_p2_pa: 2.0e3}
  # basic industrial: 5 um encoder, 50 kPa noise (0.25 % FS), 10 kPa step
  - {label: basic, sensor.noise_y_m: 5.0e-6, sensor.quant_y_m: 5.0e-6, sensor.noise_v_mps: 5.0e-3,
     sensor.noise_a_mps2: 0.5, sensor.noise_p1_pa: 5.0e4, sensor.noise_p2_pa: 5.0e4,
     sensor.quant_p1_pa: 1.0e4, sensor.quant_p2_pa: 1.0e4}
grid:
  fault.ct: [0.0, {logspace: [1.0e-9, 1.0e-6, 13]}]
  fault.mu: [0.5, 2.0, 10.0]
figures:
  detection_within_s: 1.0
  probability: 0.95
  false_alarm_max: 0.05
  leak: max_fault_leak_flow_lpm
  noise_key: sensor.noise_p1_pa
