# The viz node's parameters with their defaults (a ROS 2 parameter file: --ros-args --params-file FILE).
# Written from the node's declarations; tests/nnmpc_controller/nodes/test_node_params_files.py keeps the two equal.
viz:
  ros__parameters:
    backlog: 256  # Messages queued per viewer; a slow viewer loses the oldest.
    host: 127.0.0.1  # Address the WebSocket server binds to.
    port: 8765  # TCP port of the WebSocket server (0: any free port, logged).
    vehicle: paper  # Vehicle whose body the scene draws: a shipped name or a vehicle file.
