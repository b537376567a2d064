"""Rich progress bars and tables for the CLI (presentation only)."""

from __future__ import annotations

import time

from rich.console import Console
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from scalar.experiments.baseline import leading_achievements


def _duration(seconds: float) -> str:
    seconds = int(max(seconds, 0))
    hours, rest = divmod(seconds, 3600)
    return f"{hours}h{rest // 60:02d}m" if hours else f"{rest // 60}m{rest % 60:02d}s"


class PlainLines:
    """Progress as plain lines, at most one per ``every`` seconds: what a log file, a pipe
    or a cluster job's output gets instead of a live bar (which would be cut into columns)."""

    def __init__(self, console: Console, every: float = 15.0, clock=time.monotonic):
        self.console, self.every, self.last, self.clock = console, every, 0.0, clock
        self.start = clock()
        self.since: tuple[float, float] | None = None  # (time, done) of the first report

    def line(self, text: str, force: bool = False) -> None:
        now = self.clock()
        if force or now - self.last >= self.every:
            self.last = now
            self.console.print(
                f"[{_duration(now - self.start)}] {text}", highlight=False, soft_wrap=True
            )

    def eta(self, done: float, total: float) -> str:
        """Time left at the rate of this process since its first report: a resumed run's
        ``done`` counts frames trained before it started, and the first report comes
        after compiling, so neither enters the rate."""
        now = self.clock()
        if self.since is None:
            self.since = (now, done)
            return "?"
        elapsed, gained = now - self.since[0], done - self.since[1]
        if gained <= 0 or elapsed <= 0:
            return "?"
        return _duration(elapsed * max(total - done, 0) / gained)


class TrainProgress:
    """Frames, SPS, ETA and the leading achievement rates of a training run (a live bar on
    a terminal, plain lines otherwise)."""

    def __init__(self, total_frames: int, console: Console):
        self.total = total_frames
        self.plain = None if console.is_terminal else PlainLines(console)
        self.progress = Progress(
            TextColumn("[bold]train"),
            BarColumn(),
            TextColumn("{task.completed:,.0f}/{task.total:,.0f} frames"),
            TextColumn("{task.fields[sps]:>8,.0f} SPS"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            TextColumn("{task.fields[info]}"),
            console=console,
            transient=False,
        )
        self.task = self.progress.add_task("train", total=total_frames, sps=0.0, info="compiling…")
        self.started = False

    def __enter__(self) -> TrainProgress:
        if self.plain is None:
            self.progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self.plain is None:
            self.progress.__exit__(*exc)

    def update(self, record: dict) -> None:
        top = leading_achievements(record, 3)
        info = " ".join(f"{k}={v:.0%}" for k, v in top) if top else ""
        ret = record.get("return_mean")
        if ret is not None:
            info = f"R={ret:.2f} {info}"
        if self.plain is not None:
            frames = record["frames"]
            self.plain.line(
                f"frames {frames:,}/{self.total:,} ({frames / self.total:.0%})  "
                f"{record.get('sps', 0.0):,.0f} SPS  ETA {self.plain.eta(frames, self.total)}  "
                f"{info}",
                force=frames >= self.total,
            )
            return
        if not self.started:
            # the live bar's ETA is rich's speed over recent updates: start it at the
            # first report, not at 0, or a resumed run's earlier frames read as speed
            self.started = True
            self.progress.reset(self.task, completed=record["frames"])
        self.progress.update(
            self.task, completed=record["frames"], sps=record.get("sps", 0.0), info=info
        )


class EvalProgress:
    def __init__(self, episodes: int, console: Console):
        self.progress = Progress(
            TextColumn("[bold]eval"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("episodes, {task.fields[steps]:,} steps"),
            TimeElapsedColumn(),
            console=console,
        )
        self.task = self.progress.add_task("eval", total=episodes, steps=0)

    def __enter__(self) -> EvalProgress:
        self.progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.progress.__exit__(*exc)

    def update(self, done: int, total: int, steps: int) -> None:
        self.progress.update(self.task, completed=done, steps=steps)


def print_eval_table(result, console: Console | None = None) -> None:
    console = console or Console()
    table = Table(title=f"{result.policy} on {result.env}: {result.episodes} episodes")
    table.add_column("achievement")
    table.add_column("success", justify="right")
    table.add_column("± se", justify="right")
    for name, stat in sorted(result.achievements.items(), key=lambda kv: -kv[1]["rate"]):
        table.add_row(name, f"{stat['rate']:.1%}", f"{stat['se']:.1%}")
    console.print(table)
    console.print(
        f"episode length {result.length_mean:.1f} ± {result.length_se:.1f}, "
        f"return {result.return_mean:.2f}, truncated {result.truncated}"
    )
    _print_ends(console, result.to_dict())


def print_bench(result, console: Console | None = None) -> None:
    console = console or Console()
    table = Table(title=f"{result.env}, {result.num_envs} envs, width {result.hidden}")
    table.add_column("variant")
    table.add_column("steps/s", justify="right")
    for name, sps in result.sps.items():
        table.add_row(name, f"{sps:,.0f}")
    for name, ratio in result.ratios.items():
        table.add_row(f"[italic]{name}[/]", f"{ratio:.3f}")
    console.print(table)
    _print_cpu_note(console, result.cpu_note)


def _print_ends(console: Console, result: dict) -> None:
    from scalar.symbolic.endings import ends_text

    text = ends_text(result)
    if text:
        console.print(escape(text))


def _print_cpu_note(console: Console, note: str | None) -> None:
    if note:
        console.print(f"[yellow]{escape(note)}[/]")


class CurriculumView:
    """Live view of a SCALAR run: the plan, the skill in training, success, SPS, frames."""

    def __init__(self, console: Console):
        self.console = console
        self.plain = None if console.is_terminal else PlainLines(console)
        self.progress = Progress(
            TextColumn("[bold cyan]{task.fields[skill]}"),
            BarColumn(),
            TextColumn("{task.completed:,.0f}/{task.total:,.0f} skill frames"),
            TextColumn("success {task.fields[success]:>5.1%}"),
            TextColumn("on-target {task.fields[target]:>4.0%}"),
            TextColumn("{task.fields[sps]:>7,.0f} SPS"),
            TextColumn("total {task.fields[frames]:,}{task.fields[of_total]}"),
            TimeElapsedColumn(),
            console=console,
        )
        self.task = None
        self.skill = None

    def __enter__(self) -> CurriculumView:
        if self.plain is None:
            self.progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self.plain is None:
            self.progress.__exit__(*exc)

    def update(self, record: dict) -> None:
        if self.plain is not None:
            new_skill = record["skill"] != self.skill
            if new_skill:
                self.skill = record["skill"]
                self.console.print("plan: " + " → ".join(record["plan"]), highlight=False)
            budget = record["skill_budget"]
            self.plain.line(
                f"{self.skill}: {record['skill_frames']:,}/{budget:,} skill frames  "
                f"success {record['success_rate']:.1%}  "
                f"on-target {record['target_frame_fraction']:.0%}  {record['sps']:,.0f} SPS  "
                f"total {record['frames']:,}{_of_total(record)}  {curriculum_eta(record)}",
                force=new_skill,
            )
            return
        if record["skill"] != self.skill:
            if self.task is not None:
                self.progress.stop_task(self.task)
            self.skill = record["skill"]
            self.console.print("plan: " + " → ".join(record["plan"]), highlight=False)
            self.task = self.progress.add_task(
                self.skill,
                total=record["skill_budget"],
                skill=self.skill,
                success=0.0,
                target=0.0,
                sps=0.0,
                frames=0,
                of_total=_of_total(record),
            )
        self.progress.update(
            self.task,
            completed=record["skill_frames"],
            success=record["success_rate"],
            target=record["target_frame_fraction"],
            sps=record["sps"],
            frames=record["frames"],
        )


def print_scalar_eval(result: dict, console: Console | None = None) -> None:
    console = console or Console()
    g = result["goal_success"]
    console.print(
        f"[bold]{result['goal']}[/] on {result['env']}: goal success {g['rate']:.1%} ± {g['se']:.1%}"
        f" over {result['episodes']} episodes; length {result['length_mean']:.0f}"
    )
    table = Table(title="plan steps (from fresh worlds, no frontier restores)")
    table.add_column("step")
    table.add_column("success", justify="right")
    table.add_column("reached by", justify="right")
    for name, stat in result["step_success"].items():
        table.add_row(name, f"{stat['rate']:.1%}", str(stat["episodes"]))
    console.print(table)
    top = sorted(result["achievements"].items(), key=lambda kv: -kv[1]["rate"])
    console.print(
        "achievements: " + ", ".join(f"{k} {v['rate']:.0%}" for k, v in top if v["rate"] > 0)
    )
    _print_ends(console, result)
    if result.get("ungraduated"):
        below = ", ".join(f"{k} ({v:.0%} in training)" for k, v in result["ungraduated"].items())
        console.print(f"[yellow]the plan rests on skills that never graduated:[/] {below}")


def print_scalar_bench(result: dict, console: Console | None = None) -> None:
    console = console or Console()
    table = Table(
        title=f"SCALAR vs PPO-FC training, {result['num_envs']} envs, width {result['hidden']}"
    )
    table.add_column("variant")
    table.add_column("frames/s", justify="right")
    table.add_column("÷ PPO-FC", justify="right")
    table.add_column("median of rounds' ÷", justify="right")
    ppo = result["sps"]["ppo"]
    per_round = result.get("median_ratio_per_round", {})
    table.add_row("ppo-fc", f"{ppo:,.0f}", "1.000", "1.000")
    for k, sps in result["sps"].items():
        if k != "ppo":
            r = per_round.get(f"scalar_{k}/ppo")
            skills, _, rule = k.partition("-")
            table.add_row(
                f"scalar, {skills} skills" + (f" ({rule})" if rule else ""),
                f"{sps:,.0f}",
                f"{sps / ppo:.3f}",
                "" if r is None else f"{r:.3f}",
            )
    console.print(table)
    _print_cpu_note(console, result.get("cpu_note"))


def curriculum_eta(record: dict) -> str:
    """Time left at the record's SPS: to the end of the skill's budget and, with a
    --total-frames budget, of the run's. Upper bounds: a skill that graduates ends
    sooner, and the run's is the budget, not the plan."""
    sps = record.get("sps") or 0.0
    if sps <= 0:
        return "ETA ?"
    skill = max(record["skill_budget"] - record["skill_frames"], 0) / sps
    text = f"ETA skill ≤ {_duration(skill)}"
    total = record.get("total_budget")
    if total:
        text += f", run ≤ {_duration(max(total - record['frames'], 0) / sps)}"
    return text


def _of_total(record: dict) -> str:
    """``/1,000,000,000`` when the run has a --total-frames budget."""
    total = record.get("total_budget")
    return f"/{total:,}" if total else ""


def print_seed_table(summary: dict, console: Console | None = None, rows: int = 24) -> None:
    """Rates across seeds: mean ± SE and rliable's IQM with its 95% bootstrap interval."""
    console = console or Console()
    seeds = summary["seeds"]
    what = summary.get("goal") or summary.get("policy")
    table = Table(title=f"{what} on {summary['env']}: {len(seeds)} seeds {seeds}")
    for column in ("rate", "mean ± SE", "IQM [95% CI]", "per seed"):
        table.add_column(column, justify="left" if column == "rate" else "right")
    rates = summary["rates"]
    shown = [n for n in rates if not n.startswith("achievement/")]
    shown += sorted(
        (n for n in rates if n.startswith("achievement/") and rates[n]["mean"] > 0),
        key=lambda n: -rates[n]["mean"],
    )
    for name in shown[:rows]:
        r = rates[name]
        lo, hi = r["iqm_ci"]
        table.add_row(
            name.removeprefix("achievement/"),
            f"{r['mean']:.1%} ± {r['se']:.1%}",
            f"{r['iqm']:.1%} [{lo:.1%}, {hi:.1%}]",
            " ".join(f"{x:.0%}" for x in r["per_seed"]),
        )
    console.print(table)
