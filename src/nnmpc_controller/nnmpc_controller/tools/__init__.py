"""User-facing tools: the nnmpc command line (one module per subcommand), the launcher that starts a flight graph,
the ros2 entry point, and the one progress bar every long job draws."""

__all__: list[str] = []
