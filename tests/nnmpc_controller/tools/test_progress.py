"""tools/progress.Progress: the one progress bar (ETA arithmetic, disabled mode, exact output)."""

from __future__ import annotations

import io

import pytest

from nnmpc_controller.tools.progress import Progress, format_duration


class FakeClock:
    """A monotonic clock the test moves by hand."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def _bar(total: float = 10.0, **kw: object) -> tuple[Progress, io.StringIO, FakeClock]:
    clock = FakeClock()
    stream = io.StringIO()
    return Progress(total, stream=stream, clock=clock, width=10, **kw), stream, clock  # type: ignore[arg-type]


def test_format_duration() -> None:
    assert format_duration(0) == "0:00"
    assert format_duration(59.9) == "0:59"
    assert format_duration(125) == "2:05"
    assert format_duration(3600 + 62) == "1:01:02"
    assert format_duration(-3) == "0:00"


def test_eta_from_the_average_rate() -> None:
    bar, _, clock = _bar(total=40.0)
    assert bar.eta_s is None  # nothing done: no rate yet
    clock.t += 30.0
    bar.update(10.0)  # a quarter in 30 s: 90 s to go
    assert bar.fraction == 0.25
    assert bar.elapsed_s == 30.0
    assert bar.eta_s == pytest.approx(90.0)
    clock.t += 30.0
    bar.advance(10.0)  # half in 60 s: 60 s to go
    assert bar.eta_s == pytest.approx(60.0)
    bar.update(40.0)
    assert bar.eta_s == 0.0
    bar.update(55.0)  # past the total: clipped
    assert bar.fraction == 1.0 and bar.eta_s == 0.0


def test_exact_output_and_close() -> None:
    bar, stream, clock = _bar(total=4.0)
    clock.t += 12.0
    bar.update(1.0, "flight 1/4")
    assert stream.getvalue() == "\r[##........]  25% flight 1/4  0:12 elapsed, ETA 0:36"
    clock.t += 12.0
    bar.update(2.0, "x")  # shorter text: the tail of the previous line is blanked
    first = "[##........]  25% flight 1/4  0:12 elapsed, ETA 0:36"
    second = "[#####.....]  50% x  0:24 elapsed, ETA 0:24"
    assert stream.getvalue() == "\r" + first + "\r" + second + " " * (len(first) - len(second))
    bar.close()
    bar.close()  # once only
    assert stream.getvalue().endswith("ETA 0:24" + " " * (len(first) - len(second)) + "\n")
    assert stream.getvalue().count("\n") == 1
    bar.update(3.0)  # closed: draws nothing more
    assert stream.getvalue().count("\r") == 2


def test_no_text_and_no_progress_yet() -> None:
    bar, stream, _ = _bar()
    bar.update(0.0)
    assert stream.getvalue() == "\r[..........]   0%  0:00 elapsed, ETA --:--"


def test_disabled_prints_nothing(capsys: pytest.CaptureFixture[str]) -> None:
    with Progress(5, enabled=False) as bar:
        for i in range(5):
            bar.update(i + 1, f"step {i}")
    assert bar.fraction == 1.0  # it still counts
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out == ""


def test_default_stream_is_stderr_and_context_manager_ends_the_line(capsys: pytest.CaptureFixture[str]) -> None:
    with Progress(2, width=4) as bar:
        bar.advance()
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("\r[##..]  50%") and captured.err.endswith("\n")


def test_close_without_a_draw_writes_nothing() -> None:
    bar, stream, _ = _bar()
    bar.close()
    assert stream.getvalue() == ""


def test_min_interval_skips_redraws_but_not_the_last() -> None:
    bar, stream, clock = _bar(total=3.0, min_interval_s=1.0)
    bar.update(1.0)
    clock.t += 0.5
    bar.update(2.0)  # too soon: skipped
    assert stream.getvalue().count("\r") == 1
    clock.t += 0.1
    bar.update(3.0)  # the end is always drawn
    assert stream.getvalue().count("\r") == 2
    assert "100%" in stream.getvalue()


def test_total_must_be_positive() -> None:
    with pytest.raises(ValueError, match="total"):
        Progress(0)
