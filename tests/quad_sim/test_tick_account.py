"""The sim's account of late and missed ticks (quad_sim.tick_account), tick by tick."""

from __future__ import annotations

from quad_sim.tick_account import TickAccount

T = 100_000_000  # a 10 Hz tick, ns


def _fly(events: list[tuple[str, int | None]]) -> TickAccount:
    acc = TickAccount()
    for kind, stamp in events:
        if kind == "start":
            assert stamp is not None
            acc.start(stamp)
        elif kind == "cmd":
            acc.command(stamp)
        elif kind == "step":
            acc.stepped()
        else:
            acc.timed_out()
    return acc


def test_every_command_in_time_is_neither_late_nor_missed() -> None:
    events: list[tuple[str, int | None]] = []
    for k in range(5):
        events += [("start", k * T), ("cmd", k * T), ("step", None)]
    assert _fly(events).as_dict() == {"ticks": 5, "late_ticks": 0, "missed_ticks": 0}


def test_a_command_after_its_tick_was_stepped_is_late_not_missed() -> None:
    early = [("start", 0), ("cmd", 0), ("step", None), ("start", T), ("step", None), ("start", 2 * T)]
    acc = _fly([*early, ("cmd", T), ("cmd", 2 * T), ("step", None)])  # tick 1's command comes during tick 2
    assert acc.as_dict() == {"ticks": 3, "late_ticks": 1, "missed_ticks": 0}


def test_a_tick_whose_command_never_comes_is_late_and_missed_once_a_later_one_comes() -> None:
    events: list[tuple[str, int | None]] = [("start", 0), ("cmd", 0), ("step", None)]
    events += [("start", T), ("step", None)]  # no command for tick 1
    events += [("start", 2 * T), ("step", None)]  # nor in time for tick 2
    acc = _fly(events)
    assert (acc.late, acc.missed) == (2, 0)  # nothing says yet that they will not come
    acc.start(3 * T)
    acc.command(2 * T)  # tick 2's, late: tick 1's will never come now (commands arrive in order)
    acc.command(3 * T)
    acc.stepped()
    assert acc.as_dict() == {"ticks": 4, "late_ticks": 2, "missed_ticks": 1}


def test_a_command_for_an_earlier_tick_does_not_answer_the_current_one() -> None:
    acc = _fly([("start", 0), ("step", None), ("start", T), ("cmd", 0), ("step", None)])
    assert (acc.late, acc.missed) == (2, 0)


def test_an_untagged_command_answers_the_current_tick() -> None:
    assert _fly([("start", 0), ("cmd", None), ("step", None)]).late == 0


def test_a_lockstep_timeout_is_missed_and_not_late() -> None:
    acc = _fly([("start", 0), ("timeout", None), ("step", None), ("start", T), ("cmd", T), ("step", None)])
    assert acc.as_dict() == {"ticks": 2, "late_ticks": 0, "missed_ticks": 1}
