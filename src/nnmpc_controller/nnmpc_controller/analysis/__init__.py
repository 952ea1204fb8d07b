"""Flight analysis: the in-process closed-loop harness, metrics, reports, benchmarks and the paper experiments."""

__all__: list[str] = []  # a namespace: import from the modules
