# The paper's three cases (Table 3) and a fault-free run at their grid points, noise off, in
# the realistic 1 kHz setting of config/scenarios/case2.yaml (docs/remedies.md), 8 s each.
# Expected (docs/campaigns.md): Case 1 detected at 6.023 s, Case 2 at 6.631 s, Case 3 and the
# fault-free run never.   hydro-ftc campaign config/campaigns/smoke.yaml --out out/smoke
name: smoke
description: paper cases 1-3 and fault-free, perfect measurements
base: ../scenarios/case2.yaml
set:
  sim.duration_s: 8.0
seed: 1
repetitions: 1
batch_size: 4
points:
  - {label: case1, fault.ct: 4.5e-7, fault.mu: 10.0, fault.t_f_s: 6.0}   # abrupt
  - {label: case2, fault.ct: 1.0e-7, fault.mu: 0.5, fault.t_f_s: 6.0}    # incipient
  - {label: case3, fault.ct: 1.2e-8, fault.mu: 5.0, fault.t_f_s: 6.0}    # slight: tolerated
  - {label: fault_free, fault.ct: 0.0, fault.mu: 10.0, fault.t_f_s: 6.0}  # no fault
