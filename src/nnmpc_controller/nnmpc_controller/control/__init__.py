"""Control maths without ROS: linearisation and ZOH discretisation, the condensed QP on OSQP, the dynamics-model protocol."""
