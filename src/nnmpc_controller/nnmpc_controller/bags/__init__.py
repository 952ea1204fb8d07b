"""MCAP bag tools: the recorder (writer), the reader every consumer uses, and replay onto a live graph."""

__all__: list[str] = []  # a namespace: import from the modules
