# motionbev_node parameters, with their defaults:
#   ros2 run motionbev_ros motionbev_node --ros-args --params-file config/motionbev.yaml
# "/**" applies to the node under any name or namespace. (read-only) = takes effect at start only.
/**:
  ros__parameters:
    # --- inputs (read-only) ---
    points_topic: points            # sensor_msgs/PointCloud2 from the LiDAR driver
    odom_topic: odom                # nav_msgs/Odometry (pose_source: odometry), pose of the base frame
    input_reliability: best_effort  # best_effort (SensorDataQoS, live) | reliable (bag replay)
    queue_depth: 1                  # scans waiting for the worker; newest wins, drops are counted
    pipeline: true                  # network + publish of one scan overlap the next scan's features
    max_label_age_s: 0.0            # drop (and count) older labels; 0 = no limit (dynamic)
    flush_after_s: 1.0              # delayed: publish the window's pending scans after this long
                                    # without input (wall s); 0 = never (dynamic)

    # --- poses ---
    pose_source: odometry           # odometry | kiss_icp (in-process, published on ~/odometry)
    # T_base_lidar: x y z (m) roll pitch yaw (rad); TF (base <- cloud frame) wins when it has it.
    # 6 floats, 6 integers or a string "0.1 0 0.5 0 0 0" (a -p list mixing 0 and 0.1 is refused
    # by rcl itself). All zeros = not given.
    lidar_to_base: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # pose_source: kiss_icp (REP-105): ~/odometry is odom_frame -> base_frame, also on /tf
    odom_frame: odom
    base_frame: base_link
    publish_tf: true                # needs tf2_ros (a full ROS install); else ~/odometry only
    odometry_stddev: [0.05, 0.01]   # pose covariance diagonal: position (m), rotation (rad)
    pose_tolerance_s: 0.02          # extrapolation allowed past the buffered odometry (dynamic)
    pose_wait_s: 0.25               # wall time a cloud waits for newer odometry (dynamic)

    # --- model and config (read-only; mapped onto motionbev_core.config) ---
    sensor_preset: hdl64            # hdl64 | livox-avia | os1-128 | vlp16 | vlp32
    config_file: ""                 # core config YAML replacing the preset as the base config
    mode: delayed                   # delayed (labels 0.7 s late) | no_delay | causal (motion.mode)
    max_gap_s: 1.0                  # larger stamp gaps / going back restart the window
    model_path: ""                  # TorchScript model file; "" = bundled default for the mode
    device: cpu                     # cpu | cuda | auto                              (model.device)
    precision: auto                 # auto (bfloat16 on CPUs with native bf16) | float32 | bfloat16 (model.precision)
    moving_threshold: 0.0           # moving probability cut; 0 = the model file's own (model.threshold)
    evidence_gate: true             # moving clusters need motion residual (gate.enabled)
    gate_min_share: 0.35            # of their cells near a residual         (gate.min_share)
    num_threads: 1                  # torch threads; 1 with pipeline on 2 cores, else the free cores (model.num_threads)

    # --- outputs (read-only unless marked) ---
    output_depth: 10                # reliable, keep last N
    publish_labeled: true           # ~/labeled: all points and fields + label + moving_prob
    publish_moving: true            # ~/moving
    publish_static: true            # ~/static
    lazy_outputs: true              # build a cloud only while it has a subscriber (dynamic)
    publish_motion_bev: false       # ~/motion_bev debug image (32FC1, rho x phi bins)
    static_includes_out_of_range: true  # ~/static keeps finite points outside the grid (dynamic)
    diagnostics_period_s: 1.0       # /diagnostics report period
