"""MCAP bag tools: the recorder (writer), the reader every consumer uses, and replay onto a live graph."""
