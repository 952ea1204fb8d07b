# The paper's vehicle (DESIGN.md §3, Table 1): the default; every current result is computed with these numbers.
# Units: SI. Body frame FLU (thrust along body +z), world ENU. Conventions: quad_common/vehicle.py.
name: paper
source: >-
  The paper's Table 1 as fixed in DESIGN.md §3 (input limits 0 <= u_i = omega_i^2 <= 9, "+" layout,
  tau_psi = b (-u1 + u2 - u3 + u4)); quad_common.params.QuadParams() holds the same numbers.
mass: 2.0                      # kg
gravity: 9.81                  # m/s^2, along world -z
inertia:                       # kg m^2, about the centre of mass, body axes
  - [1.2, 0.0, 0.0]
  - [0.0, 1.2, 0.0]
  - [0.0, 0.0, 2.3]
input_quantity: omega_squared  # u_i = omega_i^2 [(rad/s)^2]
u_min: 0.0                     # (rad/s)^2
u_max: 9.0                     # (rad/s)^2: f_i <= 9 N, T <= 36 N
motor_time_constant: 0.0       # s: no motor lag
rotors:                        # "+" layout, arm l = 0.25 m; k = 1 N/(rad/s)^2, b = 0.2 N m/(rad/s)^2
  - {position: [0.25, 0.0, 0.0], spin: 1, thrust_coefficient: 1.0, yaw_moment_coefficient: 0.2}    # 1 at +x
  - {position: [0.0, -0.25, 0.0], spin: -1, thrust_coefficient: 1.0, yaw_moment_coefficient: 0.2}   # 2 at -y
  - {position: [-0.25, 0.0, 0.0], spin: 1, thrust_coefficient: 1.0, yaw_moment_coefficient: 0.2}   # 3 at -x
  - {position: [0.0, 0.25, 0.0], spin: -1, thrust_coefficient: 1.0, yaw_moment_coefficient: 0.2}    # 4 at +y
aerodynamics:
  A_k: 0.2                     # kg/s, eqs. (30)-(31) of DESIGN.md §3 (the builtin plant)
