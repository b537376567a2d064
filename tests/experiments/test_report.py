"""``scalar report``: one self-contained report.html from a run, seeds or experiment dir.

A tiny SCALAR run is trained once (real Craftax-Classic); the tests copy it and add
what a longer run would have written (evaluations, curves, a spec version, reviews),
fabricate baseline and experiment directories around it, and damage files on purpose.
One test renders the episode GIF; the others skip it to stay fast. Where a Chromium
binary is installed, the page is opened headless and must show without console errors.
"""

from __future__ import annotations

import base64
import html
import json
import re
import shutil
import sys
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from scalar.cli.report_cli import register
from scalar.experiments.report import markdown_html, write_report
from scalar.experiments.rundir import RunDir
from scalar.experiments.skill_graph import layout, skill_edges

sys.path.insert(0, str(Path(__file__).parents[1] / "algos" / "scalar"))
from scalar_tasks import place_table_run  # noqa: E402

SECTION_IDS = ("config", "tables", "curves", "skills", "analysis", "episode")
EVIDENCE = "--- Execution 1 ---\nSKILL: Place Table (n=1)\n<script>alert('x')</script>"


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory) -> Path:
    cfg = place_table_run(2)
    run = RunDir.create(tmp_path_factory.mktemp("report") / "run", cfg.to_dict())
    from scalar.algos.scalar.curriculum import train_scalar

    train_scalar(cfg, run)
    run.release()
    return run.path


def rate(p: float) -> dict:
    return {"rate": p, "se": 0.01}


def write_jsonl(path: Path, records: list, damaged: bool = False) -> None:
    lines = [json.dumps(r) for r in records] + (['{"frames": 1, "broken'] if damaged else [])
    path.write_text("\n".join(lines) + "\n")


def with_artifacts(run: Path) -> Path:
    """What a longer run would hold beside the library: eval, curves, analysis."""
    (run / "eval.json").write_text(
        json.dumps(
            {
                "policy": "scalar",
                "goal": "place_table",
                "episodes": 8,
                "goal_success": rate(0.5),
                "step_success": {"1. Collect Wood(2)": rate(0.9), "2. Place Table(1)": rate(0.5)},
                "achievements": {"collect_wood": rate(0.9), "place_table": rate(0.5)},
                "ends": {"success": 4, "death (energy)": 3, "running": 1},
                "deaths": {
                    "count": 3,
                    "asleep": 0.25,
                    "length_mean": 412.0,
                    "needs": {"food": 2.5, "drink": 3.0, "energy": 0.0},
                },
            }
        )
    )
    write_jsonl(
        run / "evals.jsonl", [{"frames": f, "goal_success": rate(f / 512)} for f in (128, 512)]
    )
    metrics = [{"frames": f, "skill": "Collect Wood", "success_rate": f / 256} for f in (128, 256)]
    write_jsonl(run / "metrics.jsonl", metrics, damaged=True)
    (run / "specs").mkdir()
    version = {
        "skill": "Place Table",
        "version": 1,
        "analyst": "symbolic",
        "reasons": ["requirements wood: lambda n: 1 -> lambda n: 2"],
        "diff": {"requirements": {"wood": ["lambda n: 1", "lambda n: 2"]}},
        "evidence": {"kind": "success", "executions": [{}, {}]},
        "evidence_text": EVIDENCE,
    }
    (run / "specs" / "place_table.v1.json").write_text(json.dumps(version))
    (run / "specs" / "collect_wood.v1.json").write_text("{ truncated")
    review = {"skill": "Place Table", "kind": "success", "executions": 2, "changed": True}
    write_jsonl(run / "analysis.jsonl", [review], damaged=True)
    return run


@pytest.fixture
def scalar_run(trained_run, tmp_path) -> Path:
    return with_artifacts(Path(shutil.copytree(trained_run, tmp_path / "run")))


def sections(page: str) -> dict[str, str]:
    """Each section's HTML by its h2 id."""
    parts = re.split(r'<h2 id="([a-z]+)">', page)
    return {parts[i]: parts[i + 1] for i in range(1, len(parts), 2)}


def assert_self_contained(page: str) -> None:
    assert "http://" not in page and "https://" not in page
    assert "<script" not in page and "<link" not in page
    for src in re.findall(r'src="([^"]*)"', page):
        assert src.startswith("data:image/"), src[:40]


# -- a SCALAR run ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def full_report(trained_run, tmp_path_factory) -> Path:
    """The report of the trained run with every artifact, the episode GIF included."""
    run = with_artifacts(
        Path(shutil.copytree(trained_run, tmp_path_factory.mktemp("full") / "run"))
    )
    return write_report(run)


@pytest.mark.slow
def test_a_trained_run_gets_every_section_and_an_animated_episode(full_report):
    assert full_report.name == "report.html" and (full_report.parent / "config.json").is_file()
    page = full_report.read_text()
    assert tuple(sections(page)) == SECTION_IDS
    assert_self_contained(page)
    gif = re.search(r'src="data:image/gif;base64,([^"]+)"', sections(page)["episode"])
    assert gif, sections(page)["episode"][:500]
    import imageio.v3 as iio

    frames = iio.imread(base64.b64decode(gif.group(1)), extension=".gif", index=None)
    assert frames.ndim == 4 and frames.shape[0] > 1 and frames.shape[-1] == 3
    assert "Collect Wood(2)" in sections(page)["episode"]


@pytest.mark.slow
def test_sections_of_a_run_with_analysis(scalar_run):
    page = write_report(scalar_run, scalar_run / "out.html", gif=False).read_text()
    assert_self_contained(page)
    parts = sections(page)
    assert tuple(parts) == SECTION_IDS
    assert (
        "config.json" in parts["config"]
        and "&quot;goal&quot;: &quot;place_table&quot;" in parts["config"]
    )
    assert "report machine" in parts["config"] and "jax.devices()" in parts["config"]
    assert "wall_time_s" in parts["config"] and "compilations" in parts["config"]
    assert "Trained skills (library records)" in parts["config"]
    assert "<td>Collect Wood(2)</td>" in parts["config"] and "on target" in parts["config"]
    assert "goal: place_table" in parts["tables"] and "50.0" in parts["tables"]
    assert "<td>death (energy)</td><td>3</td><td>37.5</td>" in parts["tables"]
    assert "<td>mean energy left</td><td>0.0</td>" in parts["tables"]
    assert parts["curves"].count('src="data:image/png;base64,') == 2
    assert "<svg" in parts["skills"] and "1. Collect Wood ×2" in html.unescape(parts["skills"])
    assert "2. Place Table ×1" in html.unescape(parts["skills"]) and "marker-end" in parts["skills"]
    analysis = parts["analysis"]
    assert "KB prior" in analysis and "after analysis" in analysis
    assert "Collect Wood(2) → Place Table(1)" in html.unescape(analysis)
    assert "<details><summary>success, 2 executions</summary>" in analysis
    assert "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt;" in analysis  # escaped evidence
    assert "collect_wood.v1.json" in analysis  # the damaged version is named, not fatal
    assert "skipped" in parts["episode"]


@pytest.mark.slow
def test_damaged_files_skip_their_part_with_a_note(scalar_run):
    (scalar_run / "eval.json").write_text("[1, 2")
    (scalar_run / "library" / "meta.json").write_text("{}")
    (scalar_run / "evals.jsonl").unlink()
    (scalar_run / "status.json").write_bytes(b"\xff\xfe")
    parts = sections(write_report(scalar_run, gif=False).read_text())
    assert "eval.json: unreadable" in parts["tables"]
    assert "evals.jsonl: not found" in parts["curves"]
    assert "status.json: unreadable" in parts["config"]
    assert "library/meta.json: holds no KB" in parts["skills"]
    assert 'class="note"' in parts["analysis"]


# -- baselines, seeds and experiments ---------------------------------------------------
def baseline_run(path: Path) -> Path:
    path.mkdir(parents=True)
    (path / "config.json").write_text(json.dumps({"algo": "ppo-fc", "env": {"name": "classic"}}))
    (path / "status.json").write_text(json.dumps({"state": "finished", "frames": 256}))
    achievements = {"collect_wood": rate(0.75), "place_table": rate(0.0)}
    (path / "eval.json").write_text(
        json.dumps({"policy": "ppo-fc@256", "achievements": achievements})
    )
    evals = [{"frames": f, "achievements": {"collect_wood": rate(f / 512)}} for f in (128, 256)]
    write_jsonl(path / "evals.jsonl", evals)
    write_jsonl(path / "metrics.jsonl", [{"frames": 128, "return_mean": 0.5}])
    return path


def test_a_baseline_run_has_no_skill_sections(tmp_path):
    run = baseline_run(tmp_path / "ppo")
    parts = sections(write_report(run, gif=False).read_text())
    assert "achievements: collect_wood" in parts["tables"] and "75.0" in parts["tables"]
    assert parts["curves"].count("data:image/png") == 2
    for sid in ("skills", "analysis"):
        assert "A baseline run has no skill library" in parts[sid]


def test_a_seeds_dir_shows_its_aggregate_and_its_first_seed(tmp_path):
    seeds = tmp_path / "seeds"
    baseline_run(seeds / "seed-0")
    (seeds / "seeds.json").write_text(json.dumps({"kind": "seeds", "seeds": [0], "config": {}}))
    aggregate = {"mean": 0.75, "se": 0.0, "iqm": 0.75, "iqm_ci": [0.7, 0.8], "per_seed": [0.75]}
    (seeds / "eval.json").write_text(
        json.dumps(
            {"kind": "seeds", "seeds": [0], "rates": {"achievement/collect_wood": aggregate}}
        )
    )
    parts = sections(write_report(seeds, gif=False).read_text())
    assert "achievement/collect_wood" in parts["tables"] and "[70.0, 80.0]" in parts["tables"]
    assert "<td>seed-0</td><td>finished</td>" in parts["config"]
    assert parts["curves"].count("data:image/png") == 2


@pytest.mark.slow
def test_an_experiment_dir_inlines_its_table_figures_and_first_scalar_cell(trained_run, tmp_path):
    exp = tmp_path / "exp"
    shutil.copytree(trained_run, exp / "runs" / "table" / "scalar")
    cells = [
        {"key": "ppo", "kind": "baseline", "labels": {"row": "a", "column": "PPO"}},
        {"key": "table/scalar", "kind": "scalar", "labels": {"row": "a", "column": "SCALAR"}},
    ]
    (exp / "experiment.json").write_text(json.dumps({"experiment": "analysis", "cells": cells}))
    (exp / "results.json").write_text(
        json.dumps({"cells": [{"key": "ppo", "kind": "baseline", "frames": {"mean": 256}}]})
    )
    (exp / "table.md").write_text(
        "# Title <b>\n\nnote line\n\n| setting | SCALAR |\n|---|---|\n| a | 50.0 ± 1.0 |\n"
    )
    (exp / "figures").mkdir()
    from PIL import Image

    Image.new("RGB", (4, 3), (200, 10, 10)).save(exp / "figures" / "success.png")
    page = write_report(exp, gif=False).read_text()
    assert_self_contained(page)
    parts = sections(page)
    assert "<h3>Title &lt;b&gt;</h3>" in parts["tables"] and "<td>50.0 ± 1.0</td>" in html.unescape(
        parts["tables"]
    )
    assert "success.png" in parts["curves"] and "data:image/png;base64," in parts["curves"]
    assert "table/scalar" in page and "1. Collect Wood ×2" in html.unescape(parts["skills"])


# -- small parts and bad paths ----------------------------------------------------------
def test_markdown_tables_and_the_skill_graph_layers():
    out = markdown_html("| a | b |\n|---|---|\n| <i> | 2 |")
    assert (
        out
        == "<table><thead><tr><th>a</th><th>b</th></tr></thead><tbody><tr><td>&lt;i&gt;</td><td>2</td></tr></tbody></table>"
    )
    skills = [
        {
            "skill_name": "Pickaxe",
            "requirements": {"wood": "lambda n: 1", "table": "lambda n: 1"},
            "gain": {"pickaxe": {}},
        },
        {"skill_name": "Table", "requirements": {"wood": "lambda n: 2"}, "gain": {"table": {}}},
        {"skill_name": "Wood", "requirements": {}, "gain": {"wood": {}}},
    ]
    edges = skill_edges(skills)
    assert sorted((a, b) for a, b, _ in edges) == [
        ("Table", "Pickaxe"),
        ("Wood", "Pickaxe"),
        ("Wood", "Table"),
    ]
    assert {n.name: n.layer for n in layout(skills, edges).values()} == {
        "Wood": 0,
        "Table": 1,
        "Pickaxe": 2,
    }
    cyclic = [
        {"skill_name": "A", "requirements": {"b": 1}, "gain": {"a": {}}},
        {"skill_name": "B", "requirements": {"a": 1}, "gain": {"b": {}}},
    ]
    assert max(n.layer for n in layout(cyclic, skill_edges(cyclic)).values()) <= 2


def test_a_path_that_is_no_run_is_a_clear_error(tmp_path):
    (tmp_path / "file").write_text("x")
    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "config.json").write_text("{}")
    for bad in (tmp_path / "absent", tmp_path / "file", tmp_path / "half"):
        with pytest.raises(ValueError, match="neither a run directory"):
            write_report(bad, gif=False)
    app = typer.Typer()
    register(app)
    app.command("other")(lambda: None)  # two commands, so ``report`` is a subcommand
    result = CliRunner().invoke(app, ["report", str(tmp_path / "half"), "--no-gif"])
    assert result.exit_code == 2 and "neither a run directory" in result.output
    assert not result.exception or isinstance(result.exception, SystemExit)
    result = CliRunner().invoke(
        app,
        [
            "report",
            str(baseline_run(tmp_path / "b")),
            "--no-gif",
            "--out",
            str(tmp_path / "r.html"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "r.html").is_file()


# -- in a real browser ------------------------------------------------------------------
def chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.slow
@pytest.mark.skipif(chromium() is None, reason="no chromium or chromium-browser on PATH")
def test_the_page_opens_in_headless_chromium_without_errors(full_report, tmp_path):
    """Chromium over the DevTools protocol: every section is on the page, the episode
    GIF plays (its pixels change between screenshots), and the browser logs no console
    error or warning, no uncaught exception and no failed load (nothing is fetched)."""
    from chromium_cdp import open_page

    visit = open_page(chromium(), full_report)
    (tmp_path / "report.png").write_bytes(visit.screenshot)
    assert visit.screenshot.startswith(b"\x89PNG") and len(visit.screenshot) > 10_000
    assert visit.problems == []
    expected = re.findall(r"<h2[^>]*>(.*?)</h2>", full_report.read_text())
    assert visit.headings == [html.unescape(h) for h in expected] and len(expected) == len(
        SECTION_IDS
    )
    assert len(visit.gif_frames) == 4 and len(set(visit.gif_frames)) >= 2
