"""Live view and Foxglove layout."""
