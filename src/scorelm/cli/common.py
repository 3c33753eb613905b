"""What every ``scorelm`` command shares: the application objects, consoles and progress, option parsers."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import Progress

from ..console_progress import LineProgress, make_progress
from ..profiles import check_profile


class CommandLine(typer.Typer):
    """The ``scorelm`` application: bad input ends a command with its message, not a traceback.

    A :class:`~scorelm.errors.ScoreLMError` (bad or missing input, whose message names the file and
    what was expected) reaching the top is printed as ``Error: <message>`` on stderr and exits with
    status 1; every other exception keeps its traceback (a fault of the program, not of the input).
    """

    def __call__(self, *args, **kwargs):
        from ..errors import ScoreLMError

        try:
            return super().__call__(*args, **kwargs)
        except ScoreLMError as exc:
            Console(stderr=True).print(f"[bold red]Error:[/bold red] {escape(str(exc))}")
            raise SystemExit(1) from None


app = CommandLine(add_completion=False, no_args_is_help=True, help="Radar hardware-fault diagnosis (SCORE) "
                  "and maintenance guidance through a local language model (SCORE-LM).")
lm_app = typer.Typer(no_args_is_help=True, help="The score-to-language interface.")


app.add_typer(lm_app, name="lm")


console = Console()


@app.callback()
def _process_setup() -> None:
    """Before any command: keep freed memory in the process (``allocator``; SCORELM_MALLOC=system opts out)."""
    from ..allocator import keep_freed_memory

    keep_freed_memory()


err_console = Console(stderr=True)


def _progress(to_stderr: bool = False):
    """Progress on the console (stderr when stdout carries machine-readable output): bars on a
    terminal, timestamped lines in a log (``console_progress.make_progress``)."""
    return make_progress(err_console if to_stderr else console)


class _RecordingBars:
    """A progress task (bar or log lines) per recording for ``(recording, done, total)`` callbacks.

    Callbacks come after work is done, so a recording's task starts at its first report with that
    work counted as done: the ETA is the rate of the frames timed since (as in :class:`_EpochTasks`)."""

    def __init__(self, progress: "Progress | LineProgress", verb: str):
        self.p, self.verb, self.tasks = progress, verb, {}

    def __call__(self, rec: str, done: int, total: int) -> None:
        if rec not in self.tasks:
            self.tasks[rec] = self.p.add_task(f"{self.verb} {rec}", total=total, completed=done)
        self.p.update(self.tasks[rec], completed=done)


def _workers(workers: int) -> int:
    return workers if workers > 0 else max(1, os.cpu_count() or 1)


def _int_list(text: str, option: str) -> list[int]:
    """'0,1,2' -> [0, 1, 2]; a BadParameter naming the option otherwise."""
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        values = []
    if not values:
        raise typer.BadParameter(f"{option} takes comma-separated integers such as 0,1,2; got {text!r}")
    return values


def _check_profile(name: str) -> str:
    """:func:`profiles.check_profile` for a ``--profile`` option: an unknown name is a BadParameter."""
    try:
        return check_profile(name)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None


def _check_window(window: int, option: str = "--window") -> int:
    """A window length option: at least one frame, else BadParameter."""
    if window < 1:
        raise typer.BadParameter(f"{option} must be at least 1 frame; got {window}")
    return window


def _fold_targets(folds: str) -> Optional[list[str]]:
    """``--folds``: None for 'all', else the canonical held-out recordings; BadParameter naming an unknown one."""
    from ..protocol.folds import make_folds
    from ..recordings import canonical_name

    if folds == "all":
        return None
    faults = {f.target for f in make_folds()}
    out = []
    for name in (f.strip() for f in folds.split(",")):
        try:
            canon = canonical_name(name)
        except KeyError as exc:
            raise typer.BadParameter(str(exc.args[0]) if exc.args else str(exc)) from None
        if canon not in faults:
            raise typer.BadParameter(f"--folds: {name!r} is not a held-out fault recording; choose among "
                                     f"{', '.join(sorted(faults))}, or 'all'")
        out.append(canon)
    return out


# --------------------------------------------------------------------------- raw-input options
RADR_KEY_HELP = ("ROLE=NAME: the Rad-R cache's dataset for ROLE (capture, frame_idx, iq, rd_map, fault, severity, "
                 "time, ego_speed) when it is not among the names tried by default; repeatable")


def _radr_keys(values: Optional[list[str]]) -> Optional[dict]:
    """``--radr-key ROLE=NAME`` options as a key map (None when none is given); BadParameter naming a bad one."""
    from ..io.radr import DEFAULT_KEYS

    if not values:
        return None
    out = {}
    for v in values:
        role, sep, name = v.partition("=")
        role, name = role.strip(), name.strip()
        if not sep or not name or role not in DEFAULT_KEYS:
            raise typer.BadParameter(f"--radr-key must be ROLE=NAME with ROLE one of {', '.join(DEFAULT_KEYS)}; "
                                     f"got {v!r}")
        out[role] = name
    return out


class _EpochTasks:
    """One progress task per fitting job, advanced after each training epoch.

    A fit reports after each epoch, so the task starts at its first report with those epochs done
    (a resumed fit's also counts the epochs it restored): the ETA is the rate of the epochs timed
    since, not of an epoch whose start the task never saw."""

    def __init__(self, progress):
        self.p, self.tasks = progress, {}

    def __call__(self, job, done: int, total: int) -> None:
        if job not in self.tasks:
            self.tasks[job] = self.p.add_task(f"fit {job.method_label} {job.target} s{job.seed}: epoch", total=total,
                                              completed=done)
        self.p.update(self.tasks[job], completed=done)

    def close(self, job) -> None:
        task = self.tasks.pop(job, None)
        if task is not None and hasattr(self.p, "remove_task"):
            self.p.remove_task(task)                 # a live bar leaves the terminal; log lines stay


def _emit_section(section: str, report_dir: Optional[Path], name: str) -> None:
    """Print a study's Markdown section (plain, unwrapped) and, when asked, copy it into ``report_dir``."""
    if report_dir is not None:
        from ..atomic import atomic_path

        with atomic_path(Path(report_dir) / name, ".md.part") as tmp:
            tmp.write_text(section)
    typer.echo(section)
