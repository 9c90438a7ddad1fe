# Parameters of the `recorder` node (hydro_ftc.ros.recorder_node), ros__parameters form.
# Use: recorder --ros-args --params-file config/recorder.yaml -p bag_path:=out/run1
recorder:
  ros__parameters:
    bag_path: ""               # empty: rosbag2_<date>-<time> in the working directory
    topics: [/hydro/state, /hydro/plant_truth, /hydro/command, /hydro/controller_status,
             /hydro/detector_status, /hydro/fault_flag, /hydro/fault_class, /hydro/residual,
             /hydro/run_config,
             /clock, /diagnostics]
    compression: zstd          # none | zstd | lz4 (MCAP chunk compression)
    chunk_size_bytes: 786432   # 768 KiB uncompressed per chunk
    flush_interval_s: 1.0      # a chunk is written at least this often (SIGKILL loses <= this)
    qos_depth: 5000
    writer_gather_s: 0.01      # the writer thread collects messages this long per wake-up
    discovery_period_s: 0.1
    status_period_s: 1.0
