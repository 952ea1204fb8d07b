"""User-facing tools: the nnmpc command line (one module per subcommand), the launcher that starts a flight graph,
the ``ros2`` command for machines without ros2cli (``ros2cli_compat``: run, topic, node, param, bag info, interface),
and the one progress bar every long job draws."""

__all__: list[str] = []
