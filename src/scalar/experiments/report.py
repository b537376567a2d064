"""``scalar report``: one self-contained report.html for a run, seeds or experiment directory.

A run's results are spread over a dozen files (config, status, evaluations, curves, the
KB as trained, spec versions, the policy itself); the page puts them side by side:
config and hardware, rate tables, curves, the skill graph, what analysis corrected and
why, and an episode of the trained policy. Every image is inlined (PNG and GIF as data
URIs, the graph as inline SVG) and there is no external CSS or script, so the file can
be mailed or opened offline. A damaged or missing file skips its part with a one-line
note; nothing read from disk reaches the page unescaped.
"""

from __future__ import annotations

import os
import platform
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

from scalar.experiments.episode import BLOCK_PIXELS, baseline_episode, scalar_episode
from scalar.experiments.report_analysis import corrections_html, reviews_html
from scalar.experiments.report_curves import curve_pngs
from scalar.experiments.report_html import img, markdown_html, note, pre_json, table
from scalar.experiments.report_io import (
    Skip,
    esc,
    goal_plan,
    plan_text,
    read_json,
    run_config,
)
from scalar.experiments.report_tables import (
    cells_html,
    eval_html,
    records_html,
    seed_status_html,
    seeds_rates_html,
    status_rows,
)
from scalar.experiments.rundir import write_text_atomic
from scalar.experiments.skill_graph import skill_graph_svg


@dataclass(frozen=True)
class Subject:
    """What the report is about: the directory, its kind, and the run whose library,
    spec versions and policy fill the run-level sections (None: there is none)."""

    path: Path
    kind: str  # run | seeds | experiment
    run: Path | None
    where: str
    """One sentence saying which run the run-level sections show."""


# -- reading files that may be damaged --------------------------------------------------


def _status(run: Path) -> str | None:
    try:
        return read_json(run / "status.json").get("state")
    except Skip:
        return None


# -- what the path is -------------------------------------------------------------------
def subject_of(path: Path) -> Subject:
    """The Subject at ``path``; ValueError (one line) when it is none of the three kinds."""
    path = Path(path)
    if (path / "experiment.json").is_file():
        run, key = _first_scalar_cell(path)
        where = f"Run-level sections show cell {key} ({run})." if run else ""
        return Subject(path, "experiment", run, where or "No finished SCALAR cell to show.")
    if (path / "seeds.json").is_file():
        run = path / "seed-0"
        return Subject(path, "seeds", run, f"Run-level sections show {run.name}.")
    if (path / "config.json").is_file() and (path / "status.json").is_file():
        return Subject(path, "run", path, "")
    raise ValueError(
        f"{path} is neither a run directory (config.json + status.json) "
        "nor an experiment directory (experiment.json)"
    )


def _first_scalar_cell(exp_dir: Path) -> tuple[Path | None, str]:
    try:
        cells = read_json(exp_dir / "experiment.json").get("cells", [])
    except Skip:
        return None, ""
    for cell in cells if isinstance(cells, list) else []:
        if not isinstance(cell, dict) or cell.get("kind") != "scalar":
            continue
        path = exp_dir / "runs" / str(cell.get("key"))
        run = path / "seed-0" if (path / "seeds.json").is_file() else path
        if _status(run) == "finished" and (run / "library" / "meta.json").is_file():
            return run, str(cell.get("key"))
    return None, ""


def is_scalar(run: Path) -> bool:
    config = read_json(run / "config.json")
    return str(config.get("algo", "")).lower() == "scalar"


# -- 1. config and hardware ------------------------------------------------------------
def hardware_html() -> str:
    import jax

    rows = [
        ["platform", platform.platform()],
        ["python", platform.python_version()],
        ["CPU count", os.cpu_count()],
        ["jax", jax.__version__],
        ["jax.devices()", ", ".join(f"{d.platform}:{d.device_kind}" for d in jax.devices())],
    ]
    return "<h3>Hardware (report machine)</h3>" + table(["", "value"], rows)


def config_section(subject: Subject) -> str:
    path = subject.path
    if subject.kind == "experiment":
        parts = [
            ("experiment.json", lambda: pre_json(read_json(path / "experiment.json"))),
            ("Cells (results.json)", lambda: cells_html(path)),
        ]
    elif subject.kind == "seeds":
        parts = [
            ("seeds.json", lambda: pre_json(read_json(path / "seeds.json"))),
            ("status.json per seed", lambda: seed_status_html(path)),
        ]
    else:
        parts = [
            ("config.json", lambda: pre_json(read_json(path / "config.json"))),
            ("status.json", lambda: table(["", ""], status_rows(read_json(path / "status.json")))),
        ]
        if is_scalar(path):
            parts.append(("Trained skills (library records)", lambda: records_html(path)))
    shown = [f"<h3>{esc(title)}</h3>{guarded(build)}" for title, build in parts]
    return "\n".join([*shown, guarded(hardware_html)])


# -- 2. tables and curves ---------------------------------------------------------------
def tables_section(subject: Subject) -> str:
    path = subject.path
    if subject.kind == "experiment":
        try:
            text = (path / "table.md").read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise Skip(f"table.md: {type(err).__name__}") from None
        return markdown_html(text)
    result = read_json(path / "eval.json")
    if result.get("kind") == "seeds":
        return seeds_rates_html(result)
    return eval_html(result)


def curves_section(subject: Subject) -> str:
    path = subject.path
    if subject.kind == "experiment":
        pngs = sorted((path / "figures").glob("*.png"))
        if not pngs:
            raise Skip("figures/: no PNG figures")
        parts = []
        for png in pngs:
            try:
                parts.append(
                    f"<figure>{img(png.read_bytes(), 'image/png', png.stem)}<figcaption>{esc(png.name)}</figcaption></figure>"
                )
            except OSError as err:
                parts.append(note(f"{png.name}: {type(err).__name__}"))
        return "\n".join(parts)
    runs = (
        [("", path)]
        if subject.kind == "run"
        else [(p.name, p) for p in sorted(path.glob("seed-*"))]
    )
    return "\n".join(curve_pngs(runs)) or note("no curves")


# -- 3. the skill graph -----------------------------------------------------------------


def library_kb(run: Path) -> dict:
    meta = read_json(run / "library" / "meta.json")
    if not isinstance(meta.get("kb"), dict) or not isinstance(meta["kb"].get("skills"), list):
        raise Skip("library/meta.json: holds no KB")
    return meta["kb"]


def skills_section(subject: Subject) -> str:
    run = _scalar_run(subject)
    from scalar.skills import parse_kb

    kb = library_kb(run)
    skills = [s for s in kb["skills"] if isinstance(s, dict) and "skill_name" in s]
    cfg, parts = run_config(run), []
    try:
        steps = goal_plan(parse_kb(kb), cfg)
    except Exception as err:  # noqa: BLE001 - a KB that no longer plans still has a graph
        steps = []
        parts.append(note(f"the goal {cfg.goal} does not plan with this KB ({type(err).__name__})"))
    parts.append(
        f"<p>{len(skills)} skills of the KB as trained; goal <b>{esc(cfg.goal)}</b>, its plan "
        "highlighted (order, count). Hover an arrow for the keys it carries.</p>"
    )
    parts.append(skill_graph_svg(skills, steps))
    rows = [
        [
            s["skill_name"],
            _counts(s.get("requirements")),
            _counts(s.get("consumption")),
            ", ".join(s.get("gain") or {}),
            "yes" if s.get("ephemeral") else "",
        ]
        for s in skills
    ]
    parts.append(table(["skill", "requirements", "consumption", "gain", "ephemeral"], rows))
    return "\n".join(parts)


def _counts(mapping: Any) -> str:
    if not isinstance(mapping, dict):
        return ""
    return ", ".join(f"{k}: {str(v).removeprefix('lambda n:').strip()}" for k, v in mapping.items())


def _scalar_run(subject: Subject) -> Path:
    if subject.run is None:
        raise Skip(subject.where)
    if not is_scalar(subject.run):
        raise Skip("A baseline run has no skill library: no skill graph, plans or analysis.")
    return subject.run


# -- 4. analysis: plans before and after, corrected counts ------------------------------
def analysis_section(subject: Subject) -> str:
    run = _scalar_run(subject)
    from scalar.algos.scalar.run_config import load_run_kb
    from scalar.skills import parse_kb

    cfg, parts = run_config(run), []
    plans = {}
    for label, kb_of in (
        ("KB prior", lambda: load_run_kb(cfg)),
        ("after analysis", lambda: parse_kb(library_kb(run))),
    ):
        try:
            plans[label] = goal_plan(kb_of(), cfg)
        except Skip as err:
            parts.append(note(f"{label}: {err}"))
        except Exception as err:  # noqa: BLE001 - one plan that fails still shows the other
            parts.append(note(f"{label}: no plan ({type(err).__name__}: {str(err)[:200]})"))
    rows = [[label, plan_text(steps)] for label, steps in plans.items()]
    parts.append(f"<h3>Goal plan: {esc(cfg.goal)}</h3>" + table(["KB", "plan"], rows))
    parts.append("<h3>Corrected counts (specs/)</h3>" + guarded(lambda: corrections_html(run)))
    parts.append("<h3>Reviews (analysis.jsonl)</h3>" + guarded(lambda: reviews_html(run)))
    return "\n".join(parts)


# -- 5. an episode of the trained policy ------------------------------------------------


def episode_section(subject: Subject, gif: bool) -> str:
    if not gif:
        raise Skip("Episode rendering skipped (gif=False / --no-gif).")
    if subject.run is None:
        raise Skip(subject.where)
    from scalar import jaxcache

    jaxcache.enable()
    run = subject.run
    frames, caption = scalar_episode(run) if is_scalar(run) else baseline_episode(run)
    import imageio.v3 as iio
    import numpy as np

    data = iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=120, loop=0)
    return (
        f"<p>{esc(caption)} {len(frames)} frames (Craftax's renderer, {BLOCK_PIXELS} px blocks).</p>"
        + img(data, "image/gif", "episode", css="episode")
    )


# -- the page -----------------------------------------------------------------------------
CSS = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1150px;color:#222;padding:0 1em}
h2{border-bottom:2px solid #ccd;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.6em 0;font-size:13px}
th,td{border:1px solid #ccd;padding:3px 7px;text-align:left;vertical-align:top}
th{background:#eef2f7} pre{background:#f6f8fa;padding:.6em;overflow:auto;max-height:420px;font-size:12px}
.note{color:#8a5a00;font-style:italic} nav a{margin-right:1em}
img{max-width:100%} img.episode{width:432px;image-rendering:pixelated}
svg.graph{max-width:100%;height:auto;font-size:12px;font-family:system-ui,sans-serif}
details summary{cursor:pointer} figure{margin:1em 0}
"""

SECTIONS = (
    ("config", "Config and hardware"),
    ("tables", "Tables"),
    ("curves", "Curves"),
    ("skills", "Skill graph"),
    ("analysis", "Analysis: plans and corrected counts"),
    ("episode", "An episode of the trained policy"),
)


def guarded(build: Callable[[], str]) -> str:
    """``build()``, or the one-line note of why it could not be shown."""
    try:
        return build()
    except Skip as err:
        return note(str(err))
    except Exception as err:  # noqa: BLE001 - one damaged part must not lose the page
        return note(f"could not show this part: {type(err).__name__}: {str(err)[:300]}")


def report_html(subject: Subject, gif: bool = True) -> str:
    builders = {
        "config": lambda: config_section(subject),
        "tables": lambda: tables_section(subject),
        "curves": lambda: curves_section(subject),
        "skills": lambda: skills_section(subject),
        "analysis": lambda: analysis_section(subject),
        "episode": lambda: episode_section(subject, gif),
    }
    nav = "".join(f'<a href="#{sid}">{esc(title)}</a>' for sid, title in SECTIONS)
    body = [
        f"<h1>scalar report: {esc(subject.path.name)}</h1>",
        f"<p>{esc(subject.kind)} directory {esc(subject.path)}; written "
        f"{esc(datetime.now().isoformat(timespec='seconds'))}. {esc(subject.where)}</p>",
        f"<nav>{nav}</nav>",
    ]
    for sid, title in SECTIONS:
        body.append(
            f'<section><h2 id="{sid}">{esc(title)}</h2>\n{guarded(builders[sid])}</section>'
        )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>scalar report: {esc(subject.path.name)}</title><style>{CSS}</style></head>"
        f"<body>\n{chr(10).join(body)}\n</body></html>\n"
    )


def write_report(path: Path, out: Path | None = None, gif: bool = True) -> Path:
    """Write the report of the run, seeds or experiment directory at ``path`` to ``out``
    (default PATH/report.html) and return where it went; ValueError for any other path."""
    subject = subject_of(Path(path))
    target = Path(out) if out is not None else subject.path / "report.html"
    page = report_html(subject, gif)
    # ASCII with character references: the page reads the same whatever the locale
    write_text_atomic(target, page.encode("ascii", "xmlcharrefreplace").decode("ascii"))
    return target
