"""Hostile inputs through the real CLI: every one should be one clear line and exit 2
(``kb validate``: its report and exit 1), never a traceback, a hang or a silent accept.

    python benchmarks/hostile_inputs.py [--out hostile.md] [--timeout 120]

Each case runs ``python -m scalar.cli.main ...`` in a fresh process on files made in a
temporary directory, and the table counts the outcomes per category. Nothing here
trains: every case must be refused before a run starts.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TRUE_KB = ROOT / "tests" / "data" / "kb" / "classic_true_recipes.json"


def _files(tmp: Path) -> dict[str, Path]:
    """Hostile files, by name."""
    kb = json.loads(TRUE_KB.read_text())
    made: dict[str, bytes | str] = {
        "binary": bytes(range(256)) * 64,
        "latin1": '{"env": "classic", "n\u00e9": 1}'.encode("latin-1"),
        "empty": "",
        "list": "[1, 2, 3]",
        "deep": "[" * 10_000 + "]" * 10_000,
        "bigint": '{"env": "classic", "x": ' + "9" * 100_000 + "}",
        "huge": '{"pad": "' + "x" * 9_000_000 + '"}',
        "dupkeys": '{"env": "classic", "env": "craftax", "skills": []}',
        "truncated": TRUE_KB.read_text()[:500],
        "nan": '{"env": "classic", "x": NaN}',
    }
    code = json.loads(json.dumps(kb))
    code["skills"][0]["gain"]["wood"]["expression"] = "__import__('os').system('true')"
    made["code_expr"] = json.dumps(code)
    enote = json.loads(json.dumps(kb))
    enote["skills"][1]["requirements"]["wood"] = "lambda n: 1e400"
    made["enotation"] = json.dumps(enote)
    neg = json.loads(json.dumps(kb))
    neg["skills"][1]["requirements"]["wood"] = "lambda n: -3"
    made["negative"] = json.dumps(neg)
    unknown = json.loads(json.dumps(kb))
    unknown["skills"][1]["requirements"]["gold"] = "lambda n: 1"
    made["unknown_factor"] = json.dumps(unknown)
    many = json.loads(json.dumps(kb))
    many["skills"] = [dict(kb["skills"][0], skill_name=f"Wood {i}") for i in range(40)]
    made["over_k_max"] = json.dumps(many)
    eq = json.loads(json.dumps(kb))
    eq["skills"][0]["termination"] = [{"factor": "wood", "op": "eq", "target": "lambda n: 99"}]
    made["eq_never"] = json.dumps(eq)
    out = {}
    for name, content in made.items():
        path = tmp / f"{name}.json"
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        out[name] = path
    fifo = tmp / "fifo.json"
    os.mkfifo(fifo)
    out["fifo"] = fifo
    out["dir"] = tmp / "adir.json"
    out["dir"].mkdir()
    out["devzero"] = Path("/dev/zero")
    recipe_bad = {
        "recipe_below_game": {
            "recipes": {"PLACE_TABLE": {"requires": {"wood": 1}, "consumes": {}}}
        },
        "recipe_over_cap": {"recipes": {"PLACE_TABLE": {"requires": {"wood": 99}, "consumes": {}}}},
        "recipe_unknown_item": {
            "recipes": {"PLACE_TABLE": {"requires": {"gold": 3}, "consumes": {}}}
        },
        "recipe_wrong_env": {"env": "craftax", "recipes": {}},
        "recipe_float": {"recipes": {"PLACE_TABLE": {"requires": {"wood": 2.5}, "consumes": {}}}},
    }
    for name, data in recipe_bad.items():
        path = tmp / f"{name}.json"
        path.write_text(json.dumps(data))
        out[name] = path
    return out


def _runs(tmp: Path) -> dict[str, Path]:
    """Broken run directories, by name."""
    out = {}

    def run(name: str, files: dict[str, str]) -> None:
        path = tmp / "runs" / name
        path.mkdir(parents=True)
        for rel, text in files.items():
            (path / rel).parent.mkdir(parents=True, exist_ok=True)
            (path / rel).write_text(text)
        out[name] = path

    run("no_config", {"status.json": "{}"})
    run("config_list", {"config.json": "[]", "status.json": "{}"})
    run("config_garbage", {"config.json": "{not json", "status.json": "{}"})
    run("unknown_algo", {"config.json": '{"algo": "ppo-magic"}', "status.json": "{}"})
    run("status_string", {"config.json": '{"algo": "ppo-fc"}', "status.json": '"running"'})
    scalar = json.dumps({"algo": "scalar", "env": {"name": "classic"}, "goal": "place_table"})
    run("library_garbage", {"config.json": scalar, "status.json": '{"state": "finished"}',
                            "library/meta.json": "{]"})  # fmt: skip
    run("unfinished", {"config.json": scalar, "status.json": '{"state": "running"}'})
    run("specs_garbage", {"config.json": scalar, "status.json": "{}", "specs/x.v1.json": "\x00"})
    run("seeds_garbage", {"seeds.json": '{"kind": "seeds", "seeds": "many"}'})
    return out


def cases(tmp: Path) -> list[tuple[str, str, list[str]]]:
    """(category, name, argv) for every hostile input."""
    f, r = _files(tmp), _runs(tmp)
    out: list[tuple[str, str, list[str]]] = []
    kb_files = [k for k in f if not k.startswith("recipe_")]
    for name in kb_files:
        out.append(("KB file: kb validate", name, ["kb", "validate", str(f[name])]))
        out.append(
            ("KB file: train --kb", name, ["train", "--goal", "place_table", "--kb", str(f[name])])
        )
    for name in ("binary", "deep", "bigint", "fifo", "devzero", "code_expr"):
        out.append(
            ("KB file: plan --kb", name, ["plan", "--goal", "place_table", "--kb", str(f[name])])
        )
    for name in [k for k in f if k.startswith("recipe_")] + [
        "binary",
        "deep",
        "fifo",
        "dir",
        "list",
    ]:
        out.append(
            (
                "recipe file: train --recipes",
                name,
                ["train", "--goal", "place_table", "--recipes", str(f[name])],
            )
        )
        out.append(
            (
                "recipe file: baseline --recipes",
                name,
                ["baseline", "ppo-fc", "--recipes", str(f[name])],
            )
        )
    goals = [
        "collect_wood:" + "9" * 400,
        "",
        "   ",
        "fly_to_moon",
        "collect_wood:-3",
        "\u202e\u200b",
        "x" * 10_000,
    ]
    for i, goal in enumerate(goals):
        out.append(("goal string", f"goal-{i}", ["train", "--goal", goal]))
        out.append(("goal string", f"plan-goal-{i}", ["plan", "--goal", goal]))
    flags = [
        ["baseline", "ppo-fc", "--frames", "0"],
        ["baseline", "ppo-fc", "--frames", "-1"],
        ["baseline", "ppo-fc", "--num-envs", "0"],
        ["baseline", "ppo-fc", "--seeds", "0"],
        ["baseline", "ppo-fc", "--eval-every", "-5"],
        ["baseline", "ppo-fc", "--eval-episodes", "0"],
        ["baseline", "ppo-fc", "--set", "lr=nan"],
        ["baseline", "ppo-fc", "--set", "num_envs=1e99"],
        ["baseline", "ppo-fc", "--vmap-seeds"],
        ["train", "--goal", "place_table", "--reset-prob", "nan"],
        ["train", "--goal", "place_table", "--frames-per-skill", "-1"],
        ["train", "--goal", "place_table", "--total-frames", "0"],
        ["train", "--goal", "place_table", "--max-skills", "0"],
        ["train", "--goal", "place_table", "--graduate-at", "0"],
        ["train", "--goal", "place_table", "--llm-budget-usd", "-1"],
        ["train", "--goal", "place_table", "--backbone", "lstm"],
        ["train", "--goal", "place_table", "--no-memory-restores"],
        ["train", "--goal", "place_table", "--train-experts", "all"],
        ["train", "--goal", "eat_plant", "--survival-review", "every"],
        ["eval", "--random", "--episodes", "0"],
        ["eval", "--random", "--max-steps", "-1"],
        ["eval", "--random", "--out", str(tmp)],
        ["bench", "--num-envs", "0"],
    ]
    for argv in flags:
        out.append(("numeric and option flags", " ".join(argv[:1] + argv[-2:]), argv))
    for name, path in r.items():
        out.append(("run directory: eval", name, ["eval", str(path)]))
        out.append(("run directory: resume", name, ["resume", str(path)]))
        if name not in ("seeds_garbage",):
            out.append(("run directory: history/analyze", name, ["history", str(path)]))
            out.append(
                ("run directory: history/analyze", f"analyze {name}", ["analyze", str(path)])
            )
    out.append(("run directory: eval", "missing", ["eval", str(tmp / "nope")]))
    cache = tmp / "cache.sqlite"
    cache.write_bytes(b"this is not sqlite" * 100)
    env = ["--llm", "openai:gpt-4o-mini", "--llm-offline", "--llm-cache", str(cache)]
    out.append(
        (
            "LLM cache",
            "corrupt cache",
            ["kb", "propose", "--env", "classic", *env, "--out", str(tmp / "k.json")],
        )
    )
    return out


BY_DESIGN = {
    ("run directory: history/analyze", name): why
    for name, why in {
        "library_garbage": "history reads specs/ only; the library is not needed",
        "unfinished": "a live or crashed run's corrections so far are worth listing",
        "specs_garbage": "the unreadable version is named as skipped, the rest listed",
    }.items()
}
"""Cases where success (exit 0) is the right answer, with why: counted apart."""


def classify(proc: subprocess.CompletedProcess | None) -> str:
    if proc is None:
        return "hang"
    err = proc.stderr + proc.stdout
    if "Traceback (most recent call last)" in err:
        return "traceback"
    if proc.returncode == 0:
        return "accepted"
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    if proc.returncode in (1, 2) and (proc.returncode == 1 or len(lines) == 1):
        return "clean"
    return f"exit {proc.returncode}, {len(lines)} lines"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="Also write the table here.")
    parser.add_argument("--timeout", type=float, default=120.0)
    args = parser.parse_args()
    env = dict(os.environ, COLUMNS="200", OPENAI_API_KEY="sk-none")
    rows, bad = Counter(), []
    with tempfile.TemporaryDirectory() as tmp:
        for category, name, argv in cases(Path(tmp)):
            try:
                proc = subprocess.run(
                    [sys.executable, "-m", "scalar.cli.main", *argv],
                    capture_output=True,
                    text=True,
                    timeout=args.timeout,
                    env=env,
                    cwd=tmp,
                )
            except subprocess.TimeoutExpired:
                proc = None
            outcome = classify(proc)
            if outcome == "accepted" and (category, name) in BY_DESIGN:
                outcome = "accepted by design"
            rows[(category, outcome)] += 1
            if outcome not in ("clean", "accepted by design"):
                tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] if proc else ["hang"]
                bad.append(f"- {category} / {name}: {outcome}: {tail[0][:200] if tail else ''}")
            print(f"{outcome:>10}  {category} / {name}", flush=True)
    categories = sorted({c for c, _ in rows})
    outcomes = ["clean", "accepted by design", "traceback", "hang", "accepted"]
    other = sorted({o for _, o in rows} - set(outcomes))
    head = "| category | " + " | ".join(outcomes + other) + " |"
    lines = [head, "|" + "---|" * (len(outcomes + other) + 1)]
    for c in categories:
        lines.append(f"| {c} | " + " | ".join(str(rows[(c, o)]) for o in outcomes + other) + " |")
    total = sum(rows.values())
    clean = sum(v for (c, o), v in rows.items() if o == "clean")
    fine = sum(v for (c, o), v in rows.items() if o == "accepted by design")
    summary = f"{clean} of {total} clean, {fine} accepted by design:"
    designed = [f"- {c} / {n}: {why}" for (c, n), why in BY_DESIGN.items()]
    table = "\n".join(lines) + f"\n\n{summary}\n" + "\n".join(designed + bad) + "\n"
    print(table)
    if args.out:
        args.out.write_text(table)


if __name__ == "__main__":
    main()
