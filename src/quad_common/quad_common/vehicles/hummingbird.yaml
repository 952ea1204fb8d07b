# The AscTec Hummingbird as RotorPy publishes it. Units: SI. Body frame FLU (thrust along body +z), world ENU.
# Conventions: quad_common/vehicle.py. Our spin = -RotorPy's rotor_directions ([1, -1, 1, -1] there).
name: hummingbird
source: >-
  RotorPy 3.0.0 (PyPI rotorpy==3.0.0), rotorpy.vehicles.hummingbird_params.quad_params; RotorPy: Folk, Paulos
  and Kumar, "RotorPy: A Python-based Multirotor Simulator with Aerodynamics for Education and Research",
  arXiv:2306.04485 (2023). The module cites https://digitalrepository.unm.edu/cgi/viewcontent.cgi?article=1189&context=ece_etds
  and https://ieeexplore.ieee.org/stamp/stamp.jsp?arnumber=7991501, and notes that k_d and k_z are an order of
  magnitude smaller than measured. Not carried over: rotor_radius 0.10 m and rI (the IMU at the centre of
  mass), which RotorPy's dynamics do not use, and motor_noise_std 0.0.
mass: 0.5                      # kg
gravity: 9.81                  # m/s^2 (RotorPy's fixed g)
inertia:                       # kg m^2 (Ixx, Iyy, Izz; Ixy = Iyz = Ixz = 0)
  - [3.65e-03, 0.0, 0.0]
  - [0.0, 3.68e-03, 0.0]
  - [0.0, 0.0, 7.03e-03]
input_quantity: omega          # u_i = rotor speed [rad/s] (RotorPy's cmd_motor_speeds); thrust k omega^2
u_min: 0.0                     # rad/s (rotor_speed_min)
u_max: 1500.0                  # rad/s (rotor_speed_max)
motor_time_constant: 0.005     # s (tau_m)
# "x" layout at 45 deg, arm d = 0.17 m: each coordinate is RotorPy's d * 0.70710678118 = 0.12020815280060002.
# k_eta = 5.57e-06 N/(rad/s)^2, k_m = 1.36e-07 N m/(rad/s)^2.
rotors:
  - {position: [0.12020815280060002, 0.12020815280060002, 0.0], spin: -1, thrust_coefficient: 5.57e-06, yaw_moment_coefficient: 1.36e-07}    # r1
  - {position: [0.12020815280060002, -0.12020815280060002, 0.0], spin: 1, thrust_coefficient: 5.57e-06, yaw_moment_coefficient: 1.36e-07}    # r2
  - {position: [-0.12020815280060002, -0.12020815280060002, 0.0], spin: -1, thrust_coefficient: 5.57e-06, yaw_moment_coefficient: 1.36e-07}  # r3
  - {position: [-0.12020815280060002, 0.12020815280060002, 0.0], spin: 1, thrust_coefficient: 5.57e-06, yaw_moment_coefficient: 1.36e-07}   # r4
aerodynamics:
  A_k: 0.0                     # the paper's aerodynamic model is not this vehicle's: off on the builtin plant
  rotorpy:                     # RotorPy's own terms, its key names
    c_Dx: 0.5e-02              # parasitic drag, body x [N/(m/s)^2]
    c_Dy: 0.5e-02              # parasitic drag, body y [N/(m/s)^2]
    c_Dz: 1.0e-02              # parasitic drag, body z [N/(m/s)^2]
    k_d: 1.19e-04              # rotor drag [N/(rad m/s^2)]
    k_z: 2.32e-04              # induced inflow [N/(rad m/s^2)]
    k_h: 3.39e-03              # translational lift [N/(m/s)^2]
    k_flap: 0.0                # flapping moment [N m/(rad m/s^2)]
rotorpy_gains:                 # RotorPy's low-level controller gains of this set
  k_w: 1.0
  k_v: 10.0
  kp_att: 544.0
  kd_att: 46.64
