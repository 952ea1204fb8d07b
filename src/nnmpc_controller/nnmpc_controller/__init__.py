"""nnmpc_controller: the neural-ODE MPC for the quadrotor, its baselines, and the tools around them.

Subpackages, one concern each:

- ``control``: linearisation and ZOH discretisation, the condensed QP on OSQP, the dynamics-model protocol;
- ``controllers``: the registry by name (``nnmpc``, ``mpc-oracle``, ``nmpc-node``, ``nmpc-nominal``,
  ``geometric``), the cascade MPC, the nonlinear MPC, the fallback ladder;
- ``learning``: the neural ODE, datasets from bags, training, model artifacts, evaluation, data collection;
- ``bags``: the MCAP recorder, the reader every consumer uses, replay;
- ``nodes``: the ROS 2 nodes (controller, recorder), thin adapters;
- ``analysis``: the in-process harness, metrics, reports, benchmarks, the paper's experiments;
- ``tools``: the ``nnmpc`` command line, the flight launcher, the ``ros2`` entry point, the progress bar.

Only ``nodes`` and ``tools`` (and the bag replay and recorder node) import rclpy.
"""

__all__: list[str] = []  # a namespace: import from the subpackages
