# The nnmpc_controller node's parameters with their defaults for the paper vehicle (a ROS 2 parameter file:
# --ros-args --params-file FILE). Another vehicle's physical and mpc.* defaults are derived from its vehicle
# file: for it, keep only the lines you change. Written from the node's declarations;
# tests/nnmpc_controller/nodes/test_node_params_files.py keeps the two equal.
nnmpc_controller:
  ros__parameters:
    A_k: 0.2  # vehicle: aerodynamic coefficient of eqs. (30)-(31) [kg/s]; 0 turns aerodynamics off (read-only)
    Ixx: 1.2  # vehicle: roll inertia [kg m^2] (read-only)
    Iyy: 1.2  # vehicle: pitch inertia [kg m^2] (read-only)
    Izz: 2.3  # vehicle: yaw inertia [kg m^2] (read-only)
    b: 0.2  # vehicle: rotor drag constant: yaw torque b u_i [N m per input unit] (read-only)
    cmd_topic: /quad/rotor_cmd  # topic (cmd_topic) (read-only)
    controller: nnmpc  # controller: nnmpc, mpc-oracle, nmpc-node, nmpc-nominal, geometric, rotorpy-se3 (read-only)
    diagnostics_topic: /nnmpc/diagnostics  # topic (diagnostics_topic) (read-only)
    dt: 0.1  # control period Ts [s] (read-only)
    first_command_waits_for: [""]  # '/topic@node' entries: the first command waits (at most 2 s of wall time) until this node sees each node subscribed and its writer matched to it (nnmpc fly: the recorder on the outputs) (read-only)
    first_reference_wait_s: 5.0  # wall s to wait for the very first reference (DDS matching under load) before holding position (read-only)
    g: 9.81  # vehicle: gravitational acceleration [m/s^2], along -z (ENU) (read-only)
    hold_deceleration: 2.0  # m/s^2: without a usable reference, brake to rest at this rate, then hold there (read-only)
    input_dither_seed: 0  # seed of the input dither (read-only)
    input_dither_std: 0.0  # data collection: std of Gaussian dither added to each rotor input (0 = off) (read-only)
    k: 1.0  # vehicle: lift constant: rotor force f_i = k u_i [N per input unit, (rad/s)^2 or N] (read-only)
    l: 0.25  # vehicle: arm length, centre to rotor [m] (read-only)
    m: 2.0  # vehicle: vehicle mass [kg] (read-only)
    model_path: ""  # model artifact folder ('' = the shipped default model)
    mpc.attitude_horizon: 20  # MPC: prediction steps of the attitude stage
    mpc.control_horizon: 5  # MPC: free input moves Nu (held afterwards)
    mpc.disturbance_gain: 0.3  # MPC: filter gain of the estimated model residual (0 = off)
    mpc.disturbance_max: 5.0  # MPC: bound on each estimated residual acceleration
    mpc.disturbance_tau_s: 0.3  # MPC: time constant over which the residual estimate fades along the horizon [s]
    mpc.du_max: 3.0  # MPC: limit on each rotor's input change per tick
    mpc.horizon: 20  # MPC: prediction steps N of the position stage
    mpc.horizon_s: 0.0  # MPC: both horizons in seconds, overriding the step counts (0 = use horizon, attitude_horizon)
    mpc.linearisation: ltv  # MPC: ltv (along the last prediction), rti (ltv prepared after the command, the first point the predicted state) or current (about the measured state)
    mpc.linearisation_spacing_s: 0.0  # MPC: ltv and rti: linearise every round(this / dt) steps of the prediction, each point held over its block (0 = every step)
    mpc.max_shift: 3  # MPC: ticks the last plan may be shifted before hover-hold
    mpc.max_tilt_rad: 0.6  # MPC: limit on the planned roll and pitch [rad]
    mpc.move_blocking: triangular  # MPC: where the moves act: none (the first Nu steps), triangular (steps 0, 1, 3, 6, 10, ...) or quadratic (0, 1, 2, 5, 10, ...)
    mpc.q_attitude: [1.0, 1.0, 1.0]  # MPC: Q on phi, theta, psi (the paper's 1, 1, 1)
    mpc.q_attitude_track: 20.0  # MPC: attitude stage: weight on the position stage's attitude plan
    mpc.q_collective_track: 20.0  # MPC: attitude stage: weight on the planned collective
    mpc.q_position: [1.5, 5.0, 5.0]  # MPC: Q on x, y, z (the paper's 1.5, 5, 5)
    mpc.q_rate_track: 1.0  # MPC: attitude stage: weight on the position stage's planned roll and pitch rates
    mpc.q_velocity: 3.0  # MPC: Q on the velocity error (the paper's 0)
    mpc.qp_eps: 0.0001  # MPC: OSQP absolute and relative tolerance
    mpc.qp_max_iter: 400  # MPC: OSQP iteration limit per QP
    mpc.r_input: 0.1  # MPC: R on each rotor's input increment (the paper's 0.1)
    mpc.time_budget_ms: 50.0  # MPC: a tick computing longer than this is a failure (fallback ladder)
    odom_timeout_s: 0.2  # simulated s of odometry age that gives the safe command (0.2: two lost 10 Hz ticks; checked every 25 ms and on every /clock step)
    odom_topic: /quad/odom  # topic (odom_topic) (read-only)
    plant: builtin  # the plant flown (builtin, rotorpy): mpc-oracle's model is its dynamics (read-only)
    predicted_path_topic: /nnmpc/predicted_path  # topic (predicted_path_topic) (read-only)
    recover_ticks: 3  # consecutive good odometry messages before leaving the safe command
    reference_timeout_s: 1.0  # simulated s after which the last reference is stale: hold position
    reference_topic: /quad/reference  # topic (reference_topic) (read-only)
    reference_wait_s: 0.5  # wall s to wait for the tick's reference before using the last one (read-only)
    u_max: 9.0  # vehicle: upper input limit, in the vehicle's input quantity (omega^2 or N) (read-only)
    u_min: 0.0  # vehicle: lower input limit, in the vehicle's input quantity (omega^2 or N) (read-only)
    vehicle: paper  # vehicle: paper, hummingbird, crazyflie or a vehicle file path (the physical parameters below override it) (read-only)
