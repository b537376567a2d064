"""``scalar report``: a run, seeds or experiment directory as one self-contained HTML page.

Thin: :mod:`scalar.experiments.report` does the work; this checks the path and says
where the page went.
"""

from __future__ import annotations

from pathlib import Path

import typer

from scalar.cli.common import console, fail


def report_cmd(
    path: Path = typer.Argument(..., help="A run, seeds or experiment directory."),
    out: Path | None = typer.Option(
        None, help="Where to write the page (default PATH/report.html)."
    ),
    no_gif: bool = typer.Option(
        False, "--no-gif", help="Skip rendering an episode of the policy (fast, no compiling)."
    ),
) -> None:
    """Write report.html: config and hardware, rate tables, curves, the skill graph, what
    analysis corrected and why, and an animated episode of the trained policy."""
    from scalar.experiments.report import write_report

    if out is not None and (out.is_dir() or not out.parent.is_dir()):
        where = "is a directory" if out.is_dir() else "is in a directory that does not exist"
        fail(f"--out {out} {where}; give a file name such as report.html")
    try:
        target = write_report(path, out, gif=not no_gif)
    except (ValueError, OSError) as err:
        fail(str(err).splitlines()[0] if str(err) else type(err).__name__)
    console.print(f"wrote {target}")


def register(app: typer.Typer) -> None:
    """Add ``report`` to ``app``."""
    app.command("report")(report_cmd)
