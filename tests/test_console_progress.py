"""Progress lines for logs: which steps print, what a line holds, and the ETA arithmetic.

No test here measures or asserts on time: line contents are checked through the pure
formatter ``progress_line``, the ETA as arithmetic of ``eta_seconds``, and the printer's
behaviour (which updates print, with which counts) on a step counter standing in for its clock.
"""
import io

from rich.console import Console

import scorelm.console_progress as cp
from scorelm.console_progress import LineProgress, _hms, eta_seconds, make_progress, progress_line


class StepCounter:
    """Stands in for the printer's clock: returns the value the test assigns (no real time)."""

    def __init__(self):
        self.value = 0.0

    def __call__(self):
        return self.value


def _printer(min_interval_s=0.0):
    lines, counter = [], StepCounter()
    return LineProgress(lines.append, min_interval_s=min_interval_s, clock=counter), lines, counter


def _counts(lines):
    return [ln.split("  ")[1] for ln in lines]


def test_eta_is_the_remaining_steps_at_the_rate_of_the_steps_made():
    assert eta_seconds(60.0, 1, 3) == 180.0
    assert eta_seconds(30.0, 1, 1) == 30.0          # a resumed task counts only its new steps
    assert eta_seconds(5.0, 0, 4) is None            # no step made yet: no rate


def test_durations_are_written_as_minutes_and_seconds_or_hours():
    assert (_hms(0), _hms(60), _hms(185), _hms(3723)) == ("0m00s", "1m00s", "3m05s", "1h02m03s")


def test_a_line_holds_counts_description_elapsed_and_an_optional_eta():
    assert progress_line("12:00:00", 1, 4, "score blockage1 s0", 60.0, 180.0) == \
        "12:00:00  1/4  score blockage1 s0  elapsed 1m00s  eta 3m00s"
    assert progress_line("12:00:00", 7, None, "frames", 5.0, None) == "12:00:00  7  frames  elapsed 0m05s"


def test_each_step_prints_one_line_with_its_count_and_description():
    p, lines, counter = _printer()
    with p:
        task = p.add_task("4 jobs", total=4)
        counter.value = 1.0
        p.update(task, advance=1, description="score blockage1 s0")
    assert _counts(lines) == ["1/4"] and lines[0].split("  ")[2] == "score blockage1 s0"


def test_updates_inside_the_print_interval_are_skipped_but_the_finished_task_always_prints():
    p, lines, counter = _printer(min_interval_s=10.0)
    task = p.add_task("frames", total=5)
    for k in range(1, 6):
        counter.value = float(k)
        p.update(task, completed=k)
    assert _counts(lines) == ["1/5", "5/5"]
    assert "eta" not in lines[-1]


def test_steps_already_done_at_add_task_do_not_count_towards_the_rate(monkeypatch):
    calls = []
    monkeypatch.setattr(cp, "eta_seconds", lambda elapsed, made, left: calls.append((made, left)) or 0.0)
    p, lines, counter = _printer()
    task = p.add_task("10 jobs", total=10, completed=8)
    counter.value = 1.0
    p.update(task, advance=1)
    assert _counts(lines) == ["8/10", "9/10"]      # a task with steps done prints its starting line
    assert calls == [(0, 2), (1, 1)]               # no step made at the start; then only the new one


def test_an_update_that_changes_nothing_prints_nothing():
    p, lines, _ = _printer()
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


def test_terminal_bars_show_a_bracketed_method_label_whole():
    buf = io.StringIO()
    con = Console(file=buf, force_terminal=True, width=160)
    p = make_progress(con)
    with p:
        t = p.add_task("score[variant=gru] vibration1 s0", total=2)
        p.update(t, advance=1)
        p.refresh()
    assert "score[variant=gru] vibration1 s0" in buf.getvalue()
