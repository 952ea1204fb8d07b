"""User-facing tools: the nnmpc command line, the launcher that starts a flight graph, and the ros2 entry point."""
