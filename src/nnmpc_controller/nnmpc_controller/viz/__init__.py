"""Live view and Foxglove layout."""

__all__: list[str] = []  # a namespace: import from the modules
