# Fault isolation (issue 17, docs/isolation.md): every fault class at three sizes, abrupt and
# incipient, 'good industrial' sensors of realistic.yaml, the realistic 1 kHz design of
# config/scenarios/case2.yaml, 10 s runs with the fault at 6 s, 4 noise seeds per point.
# Writes true_fault_class, isolated_class, isolation_time_s to results.csv and draws the
# confusion matrix (figures/confusion.png) and the target rates (report, summary.json).
# Every point also under a constant load within the design bound delta_d = 100 N, of both
# signs (plant.fe_n; issue 29). 25 points x 3 loads x 2 mu x 4 = 600 runs.
#   hydro-ftc campaign config/campaigns/isolation.yaml --workers 2 --out out/isolation
name: isolation
description: fault classes x sizes x mu, good sensors; confusion matrix and target rates
base: ../scenarios/case2.yaml
set:
  sim.duration_s: 10.0
  fault.t_f_s: 6.0
  fault.ct: 0.0
  sensor.noise_y_m: 1.0e-6
  sensor.quant_y_m: 1.0e-6
  sensor.noise_v_mps: 1.0e-3
  sensor.noise_a_mps2: 0.1
  sensor.noise_p1_pa: 1.0e4
  sensor.noise_p2_pa: 1.0e4
  sensor.quant_p1_pa: 2.0e3
  sensor.quant_p2_pa: 2.0e3
seed: 17
repetitions: 4
batch_size: 16
points:
  - {label: fault-free}
  - {label: internal 2e-8, fault.ct: 2.0e-8}
  - {label: internal 6e-8, fault.ct: 6.0e-8}
  - {label: internal 2e-7, fault.ct: 2.0e-7}
  - {label: ext A 1e-8, fault.ext_leak_a_ct: 1.0e-8}
  - {label: ext A 3e-8, fault.ext_leak_a_ct: 3.0e-8}
  - {label: ext A 6e-8, fault.ext_leak_a_ct: 6.0e-8}
  - {label: ext B 1e-8, fault.ext_leak_b_ct: 1.0e-8}
  - {label: ext B 3e-8, fault.ext_leak_b_ct: 3.0e-8}
  - {label: ext B 6e-8, fault.ext_leak_b_ct: 6.0e-8}
  - {label: supply -0.7 MPa, fault.supply_drop_pa: 7.0e5}
  - {label: supply -1.5 MPa, fault.supply_drop_pa: 1.5e6}
  - {label: supply -3 MPa, fault.supply_drop_pa: 3.0e6}
  - {label: P1 bias +1e5, fault.p1_bias_pa: 1.0e5}
  - {label: P1 bias -2e5, fault.p1_bias_pa: -2.0e5}
  - {label: P1 bias +4e5, fault.p1_bias_pa: 4.0e5}
  - {label: P2 bias +2e5, fault.p2_bias_pa: 2.0e5}
  - {label: P2 bias -1e5, fault.p2_bias_pa: -1.0e5}
  - {label: P2 bias -4e5, fault.p2_bias_pa: -4.0e5}
  - {label: friction x2, fault.friction_scale: 2.0}
  - {label: friction x3, fault.friction_scale: 3.0}
  - {label: friction x4, fault.friction_scale: 4.0}
  - {label: valve gain 0.8, fault.valve_gain_scale: 0.8}
  - {label: valve gain 0.6, fault.valve_gain_scale: 0.6}
  - {label: valve gain 0.4, fault.valve_gain_scale: 0.4}
grid:
  plant.fe_n: [-100.0, 0.0, 60.0]
  fault.mu: [0.5, 10.0]
figures:
  detection_within_s: 1.0
  probability: 0.95
  false_alarm_max: 0.05
