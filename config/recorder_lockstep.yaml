# The recorder's setting for a lockstep graph started by launch/hydro_ftc.launch.py (mode:=lockstep):
# in lockstep it logs in the simulated time the recorded data carry.
recorder:
  ros__parameters:
    sim_time_from_clock: true
