"""Which ticks the rotor command came in time for: the sim's count of late and missed ticks (no rclpy).

A tick is stamped with its simulated time t_k; the controller's command for
it carries the same stamp. The sim steps tick k at the end of its period: in
``realtime`` mode when the wall clock says so, whatever has arrived; in
``lockstep`` mode once the command has come (or ``lockstep_timeout_s`` has
passed).

- **late**: tick k was stepped before a command stamped t_k had arrived, so
  the last command was held over it (its odometry's successor went out with
  the old input). Only realtime mode has late ticks.
- **missed**: no command stamped t_k ever arrived: in realtime, one stamped
  later came first (the controller skipped the tick; commands arrive in the
  order they were sent), and in lockstep the wait for it timed out.

A late tick whose command is still on its way when the flight ends counts as
late only.
"""

from __future__ import annotations

__all__ = ["TickAccount"]


class TickAccount:
    """Counts ``ticks``, ``late`` and ``missed`` as commands arrive and ticks are stepped."""

    def __init__(self) -> None:
        self.ticks = 0
        self.late = 0
        self.missed = 0
        self._current: int | None = None  # the stamp of the tick being flown
        self._answered = False  # a command stamped with the current tick has arrived
        self._late_open: list[int] = []  # stamps of late ticks whose command has not come yet (ascending)

    def start(self, stamp_ns: int) -> None:
        """Tick ``stamp_ns`` begins (its odometry goes out)."""
        self._current, self._answered = stamp_ns, False

    def command(self, stamp_ns: int | None) -> None:
        """A command arrived, answering the tick ``stamp_ns`` (None: untagged, taken as the current tick's)."""
        if stamp_ns is None or stamp_ns == self._current:
            self._answered = True
        if stamp_ns is None or not self._late_open:
            return
        if stamp_ns in self._late_open:
            self._late_open.remove(stamp_ns)  # late, but it came
        skipped = [s for s in self._late_open if s < stamp_ns]
        if skipped:  # a later tick's command came first: these never will
            self.missed += len(skipped)
            self._late_open = [s for s in self._late_open if s > stamp_ns]

    def timed_out(self) -> None:
        """Lockstep gave up waiting for the current tick's command: missed (it will be stepped without)."""
        self.missed += 1
        self._answered = True  # accounted for: not late as well

    def stepped(self) -> None:
        """The current tick was stepped."""
        self.ticks += 1
        if not self._answered and self._current is not None:
            self.late += 1
            self._late_open.append(self._current)

    def as_dict(self) -> dict[str, int]:
        return {"ticks": self.ticks, "late_ticks": self.late, "missed_ticks": self.missed}
