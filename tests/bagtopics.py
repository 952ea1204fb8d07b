"""The topics of a flight's bag that DDS timing cannot change, for comparing two flights' bags."""

from __future__ import annotations


def flight_topics(counts: dict[str, int]) -> dict[str, int]:
    """Every topic's message count but /parameter_events'.

    The nodes' parameter declarations at start-up reach the bag only if the recorder has discovered
    /parameter_events by then (0 in one run, 48 or 54 in another on a slow hour), which is DDS timing,
    not the flight.
    """
    return {topic: n for topic, n in counts.items() if topic != "/parameter_events"}
