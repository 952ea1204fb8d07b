"""Live view and Foxglove layout."""

__all__: list[str] = []
