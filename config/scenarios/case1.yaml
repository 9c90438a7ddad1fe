# Scenario case1 (Table 3). Realistic 1 kHz setting: the paper's Section 4 plant (second-order
# valve (10), Stribeck friction), controller and detector sampled at 1 kHz with zero-order hold.
/**:
  ros__parameters:
    fault:
      ct: 4.5e-7
      mu: 10.0
      t_f_s: 6.0
    sim:
      duration_s: 30.0
