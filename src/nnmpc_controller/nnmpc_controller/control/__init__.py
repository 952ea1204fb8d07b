"""Control maths without ROS: linearisation and ZOH discretisation, the condensed QP on OSQP, the dynamics-model protocol."""

__all__: list[str] = []  # a namespace: import from the modules
