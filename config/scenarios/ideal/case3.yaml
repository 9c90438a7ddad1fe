# Scenario case3 (Table 3), the paper's idealised reading: plant valve static as in the design
# model, controller and detector evaluated at every integration step (10 kHz, one RK4 step per
# control period), true acceleration.
/**:
  ros__parameters:
    plant:
      valve_model: static
      substeps: 1
    fault:
      ct: 1.2e-8
      mu: 5.0
      t_f_s: 6.0
    design:
      acceleration: measured
    detector:
      persistence_s: 0.002        # "for a period time": covers the 0.3 ms saturation at reversals
    sim:
      duration_s: 30.0
      control_period_s: 1.0e-4
