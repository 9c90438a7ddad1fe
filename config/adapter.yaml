# Parameters of the `adapter` node (hydro_ftc.ros.adapter_node): a real driver's topics in the
# plant's place; the node takes the plant's name, /plant (docs/identification.md, section 5).
# Use, with the graph's parameter files (plant.ki_apv, sim.control_period_s):
#   ros2 run hydro_ftc adapter --ros-args --params-file identified.yaml \
#     --params-file config/adapter.yaml -p adapter.mapping_file:=my_mapping.yaml
plant:
  ros__parameters:
    adapter:
      mapping_file: ""         # required: the mapping file (config/mappings/example.yaml)
      max_age_s: 0.0           # 0: the mapping file's max_age_s
