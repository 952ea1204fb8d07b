# The Bitcraze Crazyflie 2.x as RotorPy publishes it. Units: SI. Body frame FLU (thrust along body +z), world ENU.
# Conventions: quad_common/vehicle.py. Our spin = -RotorPy's rotor_directions ([1, -1, 1, -1] there).
name: crazyflie
source: >-
  RotorPy 3.0.0 (PyPI rotorpy==3.0.0), rotorpy.vehicles.crazyflie_params.quad_params; RotorPy: Folk, Paulos
  and Kumar, "RotorPy: A Python-based Multirotor Simulator with Aerodynamics for Education and Research",
  arXiv:2306.04485 (2023). The module cites Forster, "System Identification of the Crazyflie 2.0 Nano
  Quadrocopter" (2015) for k_eta and k_m; https://bitcraze.io/2015/02/measuring-propeller-rpm-part-3,
  https://wiki.bitcraze.io/misc:investigations:thrust,
  https://commons.erau.edu/cgi/viewcontent.cgi?article=2057&context=publication and Eschmann et al.,
  "Data-Driven System Identification of Quadrotors Subject to Motor Delays" (2024, arXiv:2404.07837); it notes
  k_thrust is inferred from 14.5 g thrust at 2500 rad/s and the drag terms are mostly made up. Not carried
  over: rI (the IMU at the centre of mass) and motor_noise_std 0.0.
mass: 0.03                     # kg
gravity: 9.81                  # m/s^2 (RotorPy's fixed g)
inertia:                       # kg m^2 (Ixx, Iyy, Izz; Ixy = Iyz = Ixz = 0)
  - [1.43e-05, 0.0, 0.0]
  - [0.0, 1.43e-05, 0.0]
  - [0.0, 0.0, 2.89e-05]
input_quantity: omega          # u_i = rotor speed [rad/s] (RotorPy's cmd_motor_speeds); thrust k omega^2
u_min: 0.0                     # rad/s (rotor_speed_min)
u_max: 2500.0                  # rad/s (rotor_speed_max)
motor_time_constant: 0.072     # s (tau_m)
# "x" layout at 45 deg, arm d = 0.043 m: each coordinate is RotorPy's d * 0.70710678118 = 0.030405591590739998.
# k_eta = 2.3e-08 N/(rad/s)^2, k_m = 7.8e-10 N m/(rad/s)^2.
rotors:
  - {position: [0.030405591590739998, 0.030405591590739998, 0.0], spin: -1, thrust_coefficient: 2.3e-08, yaw_moment_coefficient: 7.8e-10}    # r1
  - {position: [0.030405591590739998, -0.030405591590739998, 0.0], spin: 1, thrust_coefficient: 2.3e-08, yaw_moment_coefficient: 7.8e-10}    # r2
  - {position: [-0.030405591590739998, -0.030405591590739998, 0.0], spin: -1, thrust_coefficient: 2.3e-08, yaw_moment_coefficient: 7.8e-10}  # r3
  - {position: [-0.030405591590739998, 0.030405591590739998, 0.0], spin: 1, thrust_coefficient: 2.3e-08, yaw_moment_coefficient: 7.8e-10}   # r4
aerodynamics:
  A_k: 0.0                     # the paper's aerodynamic model is not this vehicle's: off on the builtin plant
  rotorpy:                     # RotorPy's own terms, its key names
    c_Dx: 0.0
    c_Dy: 0.0
    c_Dz: 0.0
    k_d: 10.2506e-07           # rotor drag [N/(rad m/s^2)]
    k_z: 7.553e-07             # induced inflow [N/(rad m/s^2)]
    k_h: 0.0
    k_flap: 0.0
rotorpy_gains:                 # RotorPy's low-level controller gains of this set
  k_w: 200.0
  k_v: 10.0
  kp_att: 310.0
  kd_att: 57.0
