"""Progress for long commands: live bars on a terminal, plain timestamped lines in a log.

A rich progress bar written to a file or pipe (``nohup ... > log``, CI) shows nothing until it
ends. :func:`make_progress` returns rich's :class:`~rich.progress.Progress` on a terminal and
:class:`LineProgress` otherwise; both take ``add_task(description, total=...)`` and
``update(task, completed=..., advance=..., description=...)``, and work as context managers.
"""
from __future__ import annotations

import time
from typing import Callable, Optional

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


def _hms(seconds: float) -> str:
    """Seconds as ``1h02m03s`` / ``2m03s``."""
    s = int(round(max(0.0, seconds)))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


def eta_seconds(elapsed_s: float, steps_made: float, steps_left: float) -> float | None:
    """Remaining time at the rate of the steps made so far; None before any step was made."""
    if steps_made <= 0:
        return None
    return elapsed_s / steps_made * steps_left


def progress_line(wall: str, done: float, total: Optional[float], description: str, elapsed_s: float,
                  eta_s: Optional[float]) -> str:
    """One log line: ``wall  done/total  description  elapsed ..  [eta ..]`` (fields two spaces apart)."""
    parts = [wall, f"{done:g}/{total:g}" if total is not None else f"{done:g}", description, f"elapsed {_hms(elapsed_s)}"]
    if eta_s is not None:
        parts.append(f"eta {_hms(eta_s)}")
    return "  ".join(parts)


class LineProgress:
    """One line per step of a task, at most one per ``min_interval_s`` (a finished task always prints).

    Each line: clock time, ``done/total``, the task's description, elapsed time and an ETA from the
    rate of the steps made since the task was added (``add_task(..., completed=k)`` marks k steps
    as already done, e.g. a resumed sweep's finished jobs, which do not count towards the rate; such
    a task prints its starting line at once, as a rich bar shows it).
    """

    def __init__(self, write: Callable[[str], None], min_interval_s: float = 10.0,
                 clock: Callable[[], float] = time.monotonic, console: Optional[Console] = None):
        self.write, self.min_interval_s, self.clock = write, float(min_interval_s), clock
        self.console = console                     # like rich's Progress.console, for other messages
        self.tasks: list[dict] = []

    def __enter__(self) -> "LineProgress":
        return self

    def __exit__(self, *exc) -> None:
        return None

    def add_task(self, description: str, total: Optional[float] = None, completed: float = 0) -> int:
        now = self.clock()
        t = {"description": description, "total": total, "completed": completed, "start": now,
             "start_completed": completed, "last_print": None}
        self.tasks.append(t)
        if completed > 0:
            t["last_print"] = now
            self.write(self._line(t, now))
        return len(self.tasks) - 1

    def update(self, task_id: int, *, completed: Optional[float] = None, advance: Optional[float] = None,
               description: Optional[str] = None, total: Optional[float] = None) -> None:
        t = self.tasks[task_id]
        before = t["completed"]
        if total is not None:
            t["total"] = total
        if description is not None:
            t["description"] = description
        if completed is not None:
            t["completed"] = completed
        if advance is not None:
            t["completed"] += advance
        if t["completed"] == before:
            return
        now = self.clock()
        finished = t["total"] is not None and t["completed"] >= t["total"]
        if not finished and t["last_print"] is not None and now - t["last_print"] < self.min_interval_s:
            return
        t["last_print"] = now
        self.write(self._line(t, now))

    def _line(self, t: dict, now: float) -> str:
        done, total = t["completed"], t["total"]
        elapsed = now - t["start"]
        eta = eta_seconds(elapsed, done - t["start_completed"], total - done) if total is not None and done < total else None
        return progress_line(time.strftime("%H:%M:%S"), done, total, t["description"], elapsed, eta)


def make_progress(console: Console, min_interval_s: float = 10.0):
    """rich bars when ``console`` is a terminal, else :class:`LineProgress` printing through it."""
    if console.is_terminal:
        # descriptions are plain text (method labels such as score[variant=gru] hold brackets)
        return Progress(TextColumn("{task.description}", markup=False), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                        TimeRemainingColumn(), console=console, transient=False)
    return LineProgress(lambda line: console.print(line, highlight=False, markup=False, soft_wrap=True),
                        min_interval_s=min_interval_s, console=console)
