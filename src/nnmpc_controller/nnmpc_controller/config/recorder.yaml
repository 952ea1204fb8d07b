# The recorder node's parameters with their defaults (a ROS 2 parameter file: --ros-args --params-file FILE).
# Written from the node's declarations; tests/nnmpc_controller/nodes/test_node_params_files.py keeps the two equal.
# The two string lists have no default value (an empty YAML list has no type for rcl): they are shown commented.
recorder:
  ros__parameters:
    bag_path: ""  # MCAP file to write (required: the node refuses to start without it)
    chunk_flush_period_s: 1.0  # Simulated seconds between chunk flushes: at most this much is lost on a crash.
    discovery_period_s: 0.2  # Wall-clock seconds between topic discovery passes.
    scene: true  # Derive /nnmpc/scene (visualization_msgs/msg/MarkerArray: the vehicle, its flown path, the reference and the predicted path) from the messages of tf_from_odometry, for viewers.
    scene_period_s: 0.1  # Simulated seconds between two scenes (at most one per odometry; 0: one per odometry).
    tf_from_odometry: /quad/odom  # Odometry topic to derive a /tf stream from (frame_id -> child_frame_id), so viewers show the vehicle; empty: none.
    vehicle: paper  # Vehicle whose body the scene draws: a shipped name or a vehicle file.
    # exclude_topics: ["/rosout"]  # Topics not to record (default: none).
    # metadata: ["operator=me"]  # 'key=value' entries written to the bag's nnmpc_flight metadata record.
