# The recorder's setting for a realtime graph started by launch/hydro_ftc.launch.py (mode:=realtime):
# in lockstep it logs in the simulated time the recorded data carry.
recorder:
  ros__parameters:
    sim_time_from_clock: false
