"""Progress lines for logs: one per step, throttled, finished tasks always reported, ETA arithmetic.

Nothing here measures time: the ETA is checked as arithmetic on given numbers, and the line
printer runs on a ``StepClock`` whose value the test sets by hand.
"""
import io

from rich.console import Console

from scorelm.console_progress import LineProgress, _hms, eta_seconds, make_progress


class StepClock:
    """A clock the test advances by assignment (no real time)."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def _printer(min_interval_s=10.0):
    lines, clock = [], StepClock()
    return LineProgress(lines.append, min_interval_s=min_interval_s, clock=clock), lines, clock


def test_eta_is_the_remaining_steps_at_the_rate_of_the_steps_made():
    assert eta_seconds(60.0, 1, 3) == 180.0
    assert eta_seconds(30.0, 1, 1) == 30.0          # a resumed task counts only its new steps
    assert eta_seconds(5.0, 0, 4) is None            # no step made yet: no rate


def test_durations_are_written_as_minutes_and_seconds_or_hours():
    assert (_hms(0), _hms(60), _hms(185), _hms(3723)) == ("0m00s", "1m00s", "3m05s", "1h02m03s")


def test_each_step_prints_a_line_with_counts_description_and_eta():
    p, lines, clock = _printer()
    with p:
        task = p.add_task("4 jobs", total=4)
        clock.now = 60.0
        p.update(task, advance=1, description="score blockage1 s0")
    assert len(lines) == 1
    assert f"1/4  score blockage1 s0  elapsed {_hms(60)}  eta {_hms(eta_seconds(60, 1, 3))}" in lines[0]


def test_steps_inside_the_interval_are_skipped_but_the_last_step_always_prints():
    p, lines, clock = _printer(min_interval_s=10.0)
    task = p.add_task("frames", total=5)
    for k in range(1, 6):
        clock.now = k * 1.0
        p.update(task, completed=k)
    assert [ln.split("  ")[1] for ln in lines] == ["1/5", "5/5"]
    assert "eta" not in lines[-1]


def test_steps_already_done_at_add_task_are_not_counted_as_progress_made():
    p, lines, clock = _printer(min_interval_s=0.0)
    task = p.add_task("10 jobs", total=10, completed=8)
    clock.now = 30.0
    p.update(task, advance=1)
    assert "9/10" in lines[0] and f"eta {_hms(eta_seconds(30, 1, 1))}" in lines[0]


def test_an_update_that_changes_nothing_prints_nothing():
    p, lines, _ = _printer(min_interval_s=0.0)
    task = p.add_task("x", total=3)
    p.update(task, description="renamed")
    assert lines == []


def test_a_non_terminal_console_gets_plain_lines():
    buf = io.StringIO()
    p = make_progress(Console(file=buf, force_terminal=False), min_interval_s=0.0)
    assert isinstance(p, LineProgress)
    with p:
        t = p.add_task("2 jobs", total=2)
        p.update(t, advance=1, description="coral vibration1 s0")
    assert "1/2  coral vibration1 s0" in buf.getvalue()


def test_the_line_progress_exposes_its_console_for_other_messages_like_rich():
    buf = io.StringIO()
    con = Console(file=buf, force_terminal=False)
    p = make_progress(con)
    p.console.print("fold blockage1-excluded: done")
    assert p.console is con and "fold blockage1-excluded: done" in buf.getvalue()
