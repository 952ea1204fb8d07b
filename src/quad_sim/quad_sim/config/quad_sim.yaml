# The quad_sim node's parameters with their defaults (ROS 2 parameter file, for --params-file).
# The defaults themselves live in QuadParams, SimConfig and SimNodeConfig; tests/quad_sim/test_params_file.py
# keeps this file equal to them. Physical constants are the paper's Table 1 (shared DESIGN.md §3).
quad_sim:
  ros__parameters:
    vehicle: paper  # paper | hummingbird | crazyflie | a vehicle file path; the physical constants below override it
    plant: builtin  # builtin (this project's equations) | rotorpy (RotorPy's Multirotor)
    # RotorPy plant (plant: rotorpy only; the builtin plant refuses a non-default value). Defaults: RotorPyConfig
    rotorpy.aero: true                      # RotorPy's parasitic drag, rotor drag, induced inflow, translational lift
    rotorpy.motor_lag: true                 # RotorPy's motor dynamics (tau_m); false: rotor speeds = command at once
    rotorpy.wind: none                      # none | constant | sinusoid | dryden (needs rotorpy.aero: true)
    rotorpy.wind_velocity: [0.0, 0.0, 0.0]  # constant: m/s, world
    rotorpy.wind_amplitude: [1.0, 1.0, 1.0] # sinusoid: m/s per axis (RotorPy's SinusoidWind defaults)
    rotorpy.wind_frequency: [1.0, 1.0, 1.0] # sinusoid: Hz
    rotorpy.wind_phase: [0.0, 0.0, 0.0]     # sinusoid: s
    rotorpy.dryden_avg_wind: [0.0, 0.0, 0.0]  # dryden: mean wind, m/s (RotorPy's DrydenGust avg_wind)
    rotorpy.dryden_sig_wind: [1.0, 1.0, 1.0]  # dryden: turbulence intensity, m/s (sig_wind)
    rotorpy.dryden_altitude: 2.0              # dryden: m (altitude)
    # vehicle (Table 1): the paper vehicle's numbers; another vehicle's defaults are its own file's
    g: 9.81        # m/s^2
    m: 2.0         # kg
    l: 0.25        # m, arm length
    k: 1.0         # lift constant, f_i = k u_i
    b: 0.2         # rotor drag constant, tau_psi = b sum(+-u_i)
    A_k: 0.2       # kg/s, aerodynamic coefficient of eqs. (30)-(31); 0 = no aerodynamics
    Ixx: 1.2       # kg m^2
    Iyy: 1.2
    Izz: 2.3
    u_min: 0.0     # input limits, u_i = omega_i^2
    u_max: 9.0
    # timing
    mode: lockstep          # lockstep | realtime
    rate_hz: 10.0           # odometry and /clock rate, simulated time
    dt_internal: 0.001      # s, RK4 step (1 kHz)
    duration_s: 0.0         # simulated seconds to run, 0 = until stopped
    lockstep_timeout_s: 5.0 # wall s to wait for a tick's command before holding the last one
    max_missed_ticks: 3     # lockstep: more consecutive misses than this stop the sim (exit 1)
    start_timeout_s: 60.0   # wall s to wait for start_when_subscribed
    start_when_subscribed: [""]  # "topic:count" entries the graph must show before tick 0
    # initial state [x y z phi theta psi vx vy vz p q r]
    initial_state: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # noise (off by default), seeded
    seed: 0
    disturbance_std_linear: 0.0   # m/s^2, world frame, per tick
    disturbance_std_angular: 0.0  # rad/s^2, body frame, per tick
    noise_std_position: 0.0       # m
    noise_std_attitude: 0.0       # rad
    noise_std_velocity: 0.0       # m/s
    noise_std_rates: 0.0          # rad/s
    # names
    odom_topic: /quad/odom
    cmd_topic: /quad/rotor_cmd
    frame_id: world
    child_frame_id: base_link
