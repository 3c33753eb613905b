"""Progress lines for logs: one per step, throttled, finished tasks always reported, honest ETAs."""
from rich.console import Console

from scorelm.console_progress import LineProgress, make_progress


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _progress(min_interval_s=10.0):
    lines, clock = [], _Clock()
    return LineProgress(lines.append, min_interval_s=min_interval_s, clock=clock), lines, clock


def test_each_step_prints_a_line_with_counts_description_and_eta():
    p, lines, clock = _progress()
    with p:
        task = p.add_task("4 jobs", total=4)
        clock.t = 60.0
        p.update(task, advance=1, description="score blockage1 s0")
    assert len(lines) == 1
    assert "1/4  score blockage1 s0  elapsed 1m00s  eta 3m00s" in lines[0]


def test_steps_inside_the_interval_are_skipped_but_the_last_step_always_prints():
    p, lines, clock = _progress(min_interval_s=10.0)
    task = p.add_task("frames", total=5)
    for k in range(1, 6):
        clock.t = k * 1.0
        p.update(task, completed=k)
    assert [ln.split("  ")[1] for ln in lines] == ["1/5", "5/5"]
    assert "eta" not in lines[-1]


def test_a_resumed_task_counts_only_new_steps_towards_the_eta():
    p, lines, clock = _progress(min_interval_s=0.0)
    task = p.add_task("10 jobs", total=10, completed=8)
    clock.t = 30.0
    p.update(task, advance=1)
    assert "9/10" in lines[0] and "eta 0m30s" in lines[0]       # one new job in 30 s, one left


def test_an_update_that_changes_nothing_prints_nothing():
    p, lines, _ = _progress(min_interval_s=0.0)
    task = p.add_task("x", total=3)
    p.update(task, description="renamed")
    assert lines == []


def test_a_non_terminal_console_gets_plain_lines():
    import io

    buf = io.StringIO()
    p = make_progress(Console(file=buf, force_terminal=False), min_interval_s=0.0)
    assert isinstance(p, LineProgress)
    with p:
        t = p.add_task("2 jobs", total=2)
        p.update(t, advance=1, description="coral vibration1 s0")
    assert "1/2  coral vibration1 s0" in buf.getvalue()


def test_the_line_progress_exposes_its_console_for_other_messages_like_rich():
    import io

    buf = io.StringIO()
    con = Console(file=buf, force_terminal=False)
    p = make_progress(con)
    p.console.print("fold blockage1-excluded: done")
    assert p.console is con and "fold blockage1-excluded: done" in buf.getvalue()
