# False alarms per hour, fault-free, for the three sensor grades of realistic.yaml and a poor
# one (100 kPa pressure noise): 4 grades x 100 noise seeds x 60 s = 6.7 simulated hours
# (docs/campaigns.md, "Results").
#   hydro-ftc campaign config/campaigns/false_alarms.yaml --workers 2 --out out/false_alarms
name: false_alarms
description: fault-free, 4 sensor grades x 100 seeds x 60 s
base: ../scenarios/fault_free.yaml
set:
  sim.duration_s: 60.0
seed: 7
repetitions: 100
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
  # poor: the basic grade with 100 kPa pressure noise (0.5 % FS)
  - {label: poor, sensor.noise_y_m: 5.0e-6, sensor.quant_y_m: 5.0e-6, sensor.noise_v_mps: 5.0e-3,
     sensor.noise_a_mps2: 0.5, sensor.noise_p1_pa: 1.0e5, sensor.noise_p2_pa: 1.0e5,
     sensor.quant_p1_pa: 1.0e4, sensor.quant_p2_pa: 1.0e4}
