# Mapping of a driver's topics to the signals of hydro_ftc (docs/identification.md).
# Used by: hydro-ftc identify/replay/design-threshold BAG --map THIS, and the adapter node.
hydro_ftc_mapping:
  period_s: 0.001              # sample period T of the loop (1 kHz)
  max_age_s: 0.003             # a signal older than this at a sample: the sample is missing
  signals:
    y:  {topic: /actuator/joint_states, type: sensor_msgs/msg/JointState, joint: rod,
         field: position, unit: m}
    v:  {topic: /actuator/joint_states, type: sensor_msgs/msg/JointState, joint: rod,
         field: velocity, unit: m/s}
    p1: {topic: /actuator/pressure_a, type: sensor_msgs/msg/FluidPressure, unit: Pa}
    p2: {topic: /actuator/pressure_b, type: sensor_msgs/msg/FluidPressure, unit: Pa}
    u:  {topic: /actuator/valve_command, type: std_msgs/msg/Float64, unit: V}
  command: {topic: /actuator/valve_command, type: std_msgs/msg/Float64, unit: V}
