# Scenario fault_free (Table 3). Realistic 1 kHz setting: the paper's Section 4 plant (second-order
# valve (10), Stribeck friction), controller and detector sampled at 1 kHz with zero-order hold.
/**:
  ros__parameters:
    fault:
      ct: 0.0
      mu: 10.0
      t_f_s: 6.0
    design:                       # 1 kHz remedies, chosen in docs/remedies.md
      sf_slope_spm: 20.0          # smoother S_f = atan(20 v): no 104 N step of alpha2 per sample
      eps2: 1.0e5                 # Vr budget for the unmodelled valve lag and sampling
    detector:
      persistence_s: 0.005        # "for a period time" (Sec. 3.4): 5 samples
    sim:
      duration_s: 30.0
