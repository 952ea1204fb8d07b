"""Flight analysis: the in-process closed-loop harness, metrics, reports, benchmarks and the paper experiments."""
