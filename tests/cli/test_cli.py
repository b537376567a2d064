"""End to end through the CLI on real Craftax, with tiny sizes."""

import json

import pytest
from typer.testing import CliRunner

from scalar.cli.main import app

runner = CliRunner()


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "ppo"
    args = [
        "baseline",
        "ppo-fc",
        "--env",
        "classic",
        "--frames",
        "256",
        "--preset",
        "smoke",
        "--checkpoint-every",
        "1",
        "--log-every",
        "1",
        "--eval-every",
        "0",
        "--out",
        str(out),
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return out


def test_baseline_writes_a_complete_run(tiny_run):
    status = json.loads((tiny_run / "status.json").read_text())
    assert status["state"] == "finished" and status["frames"] == 256
    assert status["compilations"] == 1  # retrace guard: the update compiled once
    config = json.loads((tiny_run / "config.json").read_text())
    assert config["config"]["num_envs"] == 8 and config["derived"]["num_updates"] == 2
    records = [json.loads(x) for x in (tiny_run / "metrics.jsonl").read_text().splitlines()]
    assert [r["frames"] for r in records] == [128, 256]
    assert all(r["sps"] > 0 and "loss" in r for r in records)
    assert sorted(p.name for p in (tiny_run / "checkpoints").iterdir()) == ["00000001", "00000002"]
    assert any((tiny_run / "tb").iterdir())


def test_log_and_checkpoint_intervals_follow_the_frames_an_update_covers():
    from scalar.cli.runs_cli import _baseline_config

    ppo = _baseline_config("ppo-fc", "classic", 10**7, "cpu", None, None, 0, None, [])
    assert (ppo.log_every, ppo.checkpoint_every) == (1, 50)  # 16,384 frames an update
    pqn = _baseline_config("pqn", "classic", 10**7, "cpu", None, None, 0, None, [])
    assert (pqn.log_every, pqn.checkpoint_every) == (64, 3200)  # 256 frames an update
    fixed = _baseline_config("pqn", "classic", 10**7, "cpu", None, None, 0, 7, [], log_every=3)
    assert (fixed.log_every, fixed.checkpoint_every) == (3, 7)


def test_eval_writes_rates_with_standard_errors(tiny_run):
    result = runner.invoke(app, ["eval", str(tiny_run), "--episodes", "4", "--max-steps", "50"])
    assert result.exit_code == 0, result.output
    data = json.loads((tiny_run / "eval.json").read_text())
    assert data["episodes"] == 4 and 0 < data["length_mean"] <= 50
    assert set(data["achievements"]["collect_wood"]) == {"rate", "se"}
    assert len(data["achievements"]) == 22


def test_every_checkpoint_of_a_network_evaluates_with_one_program(tiny_run):
    """The saved parameters are an argument of the evaluation program, not constants
    baked into it: a second checkpoint (or seed) finds the program compiled."""
    import jax

    from scalar.experiments.evaluate import Evaluator
    from scalar.rl.checkpoint import load_saved_policy

    programs = set()
    for ckpt in sorted((tiny_run / "checkpoints").iterdir()):
        policy_of, params, env_cfg, _ = load_saved_policy(ckpt)
        evaluator = Evaluator(env_cfg, policy_of, "ppo-fc", episodes=4, max_steps=8, chunk=8)
        key = jax.random.PRNGKey(0)
        carry = jax.eval_shape(evaluator._start, params, key)
        step, cap = jax.numpy.int32(0), jax.numpy.int32(8)
        programs.add(hash(evaluator._run.lower(params, carry, key, step, cap).as_text()))
    assert len(programs) == 1


def test_recipes_are_recorded_and_honoured_by_baseline_and_eval(tmp_path):
    out = tmp_path / "changed"
    args = ["baseline", "ppo-fc", "--frames", "256", "--preset", "smoke"]
    args += ["--eval-every", "0"]
    result = runner.invoke(app, [*args, "--recipes", "table_3_wood", "--out", str(out)])
    assert result.exit_code == 0, result.output
    recipes = json.loads((out / "config.json").read_text())["env"]["recipes"]
    assert recipes == {
        "name": "table_3_wood",
        "recipes": {"PLACE_TABLE": {"requires": {"wood": 3}, "consumes": {"wood": 3}}},
    }
    evaluate = ["eval", str(out), "--episodes", "2", "--max-steps", "20"]
    assert runner.invoke(app, evaluate).exit_code == 0
    assert json.loads((out / "eval.json").read_text())["recipes"]["name"] == "table_3_wood"
    result = runner.invoke(app, [*evaluate, "--recipes", "none"])  # the game's own recipes
    assert result.exit_code == 0, result.output
    assert json.loads((out / "eval-game.json").read_text())["recipes"] is None
    assert json.loads((out / "eval.json").read_text())["recipes"]["name"] == "table_3_wood"


def test_eval_random_policy_prints_json():
    result = runner.invoke(app, ["eval", "--random", "--episodes", "4", "--max-steps", "20"])
    assert result.exit_code == 0, result.output
    assert '"policy": "random"' in result.output


def test_a_step_cap_holds_exactly_whatever_the_chunk():
    """No episode acts past --max-steps, even inside a chunk of steps that runs past it,
    and step t's randomness is its own: the result does not depend on the chunk."""
    from scalar.envs.craftax import CraftaxEnv, EnvConfig
    from scalar.experiments.evaluate import evaluate, random_policy

    env = EnvConfig("classic")
    policy = random_policy(CraftaxEnv(env).num_actions)
    runs = [evaluate(env, policy, "random", 4, seed=3, max_steps=37, chunk=c) for c in (200, 10)]
    assert runs[0].to_dict() == runs[1].to_dict()
    assert runs[0].length_mean == 37 and runs[0].truncated == 4
    assert runs[0].ends == {"running": 4} and runs[0].deaths == {"count": 0}


def test_random_agents_die_and_the_evaluation_says_of_what():
    """Episodes run to the game's end: each has one ending, read from its last state."""
    from scalar.envs.craftax import CraftaxEnv, EnvConfig
    from scalar.experiments.evaluate import evaluate, random_policy

    env = EnvConfig("classic")
    result = evaluate(env, random_policy(CraftaxEnv(env).num_actions), "random", 8, seed=1)
    assert result.truncated == 0 and sum(result.ends.values()) == 8
    causes = {"lava", "food", "drink", "energy", "health"}
    assert all(k in {f"death ({c})" for c in causes} | {"timeout"} for k in result.ends)
    died = sum(v for k, v in result.ends.items() if k.startswith("death"))
    assert died == result.deaths["count"] >= 1  # random agents do not outlive 10,000 steps
    assert 0 < result.deaths["length_mean"] <= result.length_mean * 8 / died
    assert all(0 <= v <= 9 for v in result.deaths["needs"].values())


@pytest.mark.parametrize(
    "args, message",
    [
        (["baseline", "ppo-fc", "--env", "minecraft"], "unknown env 'minecraft'"),
        (["baseline", "ppo-fc", "--frames", "0"], "--frames must be > 0"),
        (["baseline", "ppo-fc", "--frames", "-5"], "--frames must be > 0"),
        (["baseline", "ppo-fc", "--preset", "huge"], "unknown preset 'huge'"),
        (["eval", "/nonexistent/run"], "not a run directory"),
        (["eval", "--episodes", "0", "x"], "--episodes must be >= 1"),
        (["eval", "--random", "--out", "/tmp"], "is a directory"),
        (["eval", "--random", "--out", "/no/such/dir/e.json"], "does not exist"),
        (["bench", "--env", "nope"], "unknown env 'nope'"),
        (["baseline", "ppo-fc", "--recipes", "table_9_wood"], "not a variant"),
        (["baseline", "ppo-fc", "--recipes", "/no/such.json"], "no such file"),
        (["train", "--goal", "place_table", "--recipes", "/no/such.json"], "no such file"),
        (["eval", "--random", "--recipes", "iron_sword_9"], "not a variant"),
        (["baseline", "ppo-fc", "--reset-reserve", "-1"], "--reset-reserve must be >= 0"),
        (["train", "--goal", "place_table", "--reset-reserve", "-2"], "--reset-reserve must"),
        (["train", "--goal", "place_table", "--max-active", "0"], "--max-active must be in 1"),
        (["train", "--goal", "place_table", "--max-active", "33"], "--max-active must be in 1"),
        (["train", "--goal", "collect_stone", "--max-active", "2"], "already routes 3 distinct"),
        (["train", "--goal", "place_table", "--train-experts", "all"], "--train-experts must be"),
        (["train", "--goal", "eat_plant", "--survival-review", "all"], "--survival-review must be"),
        (["bench", "--scalar", "--train-experts", "one"], "--train-experts must be among"),
    ],
)
def test_bad_input_is_one_clear_line_and_exit_2(args, message):
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    assert message in result.output
    assert len([line for line in result.output.splitlines() if line.strip()]) == 1


def test_eval_refuses_an_unfinished_run_and_keeps_it(tiny_run, tmp_path):
    run = tmp_path / "half"
    run.mkdir()
    (run / "config.json").write_text('{"algo": "ppo-fc"}')
    (run / "status.json").write_text('{"state": "running"}')
    result = runner.invoke(app, ["eval", str(run)])
    assert result.exit_code == 2 and "not a finished run" in result.output
    assert sorted(p.name for p in run.iterdir()) == ["config.json", "status.json"]
    (run / "config.json").write_text("{}")
    result = runner.invoke(app, ["eval", str(run)])
    assert result.exit_code == 2 and "config.json names no algorithm" in result.output


def test_baseline_refuses_to_overwrite_a_run(tiny_run):
    before = (tiny_run / "config.json").read_text()
    result = runner.invoke(app, ["baseline", "ppo-fc", "--frames", "10", "--out", str(tiny_run)])
    assert result.exit_code == 2 and "not empty" in result.output
    assert (tiny_run / "config.json").read_text() == before


def test_history_lists_each_corrected_count(tmp_path):
    run = tmp_path / "run"
    (run / "specs").mkdir(parents=True)
    (run / "config.json").write_text('{"algo": "scalar"}')
    (run / "status.json").write_text("{}")
    version = {
        "skill": "Place Table",
        "version": 1,
        "analyst": "symbolic",
        "diff": {"consumption": {"wood": ["lambda n: 4", "lambda n: 2"]}},
        "evidence": {"kind": "success", "executions": [{}] * 10},
    }
    (run / "specs" / "place_table.v1.json").write_text(json.dumps(version))
    result = runner.invoke(app, ["history", str(run)])
    assert result.exit_code == 0, result.output
    assert "Place Table" in result.output and "lambda n: 4" in result.output
    assert "lambda n: 2" in result.output and "success, 10 executions" in result.output
    result = runner.invoke(app, ["history", str(tmp_path / "nothing")])
    assert result.exit_code == 2 and "not a run directory" in result.output
    other = tmp_path / "other"
    other.mkdir()
    (other / "status.json").write_text("{}")
    for algo, words in (("ppo-fc", "is not a SCALAR run (algo: ppo-fc)"), ("ppo-magic", "unknown")):
        (other / "config.json").write_text(json.dumps({"algo": algo}))
        result = runner.invoke(app, ["history", str(other)])
        lines = [x for x in result.output.splitlines() if x.strip()]
        assert result.exit_code == 2 and len(lines) == 1 and words in result.output, result.output
    # hand-edited or truncated versions are named and skipped; the good one still shows
    (run / "specs" / "collect_wood.v1.json").write_text("[1, 2")
    (run / "specs" / "collect_wood.v2.json").write_text('{"skill": "Collect Wood", "diff": 3}')
    (run / "specs" / "collect_wood.v3.json").write_text('"just a string"')
    result = runner.invoke(app, ["history", str(run)])
    assert result.exit_code == 0, result.output
    assert "skipped 3 unreadable version(s)" in result.output and "Place Table" in result.output


def test_broken_scalar_runs_and_caches_are_one_line(tmp_path, monkeypatch):
    """Found by benchmarks/hostile_inputs.py: each was a traceback or a silent accept."""
    scalar = json.dumps({"algo": "scalar", "env": {"name": "classic"}, "goal": "place_table"})
    cases = {
        "no_scalar_field": (scalar, '{"state": "finished"}', "missing field 'scalar'"),
        "unfinished": (scalar, '{"state": "running"}', "is not a finished run"),
        "config_list": ("[]", "{}", "a JSON list, not an object"),
    }
    for name, (config, status, words) in cases.items():
        run = tmp_path / name
        (run / "library").mkdir(parents=True)
        (run / "config.json").write_text(config)
        (run / "status.json").write_text(status)
        (run / "library" / "meta.json").write_text("{}")
        commands = [["eval", str(run)], ["history", str(run)]]
        if name != "unfinished":
            commands.append(["analyze", str(run)])
        for command in commands:
            if command[0] == "history" and name != "config_list":
                continue  # history reads only the specs of a readable run
            result = runner.invoke(app, command)
            lines = [x for x in result.output.splitlines() if x.strip()]
            assert result.exit_code == 2 and len(lines) == 1, (name, command, result.output)
            assert words in result.output, (name, command, result.output)
    cache = tmp_path / "cache.sqlite"
    cache.write_bytes(b"not a database" * 100)
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test")
    args = ["kb", "propose", "--llm", "openai:gpt-4o-mini", "--llm-offline"]
    result = runner.invoke(
        app, [*args, "--llm-cache", str(cache), "--out", str(tmp_path / "k.json")]
    )
    assert result.exit_code == 2 and "unusable" in result.output, result.output


def test_resume_refuses_a_run_another_process_owns(tmp_path):
    from scalar.experiments.rundir import RunDir

    owner = RunDir.create(tmp_path / "live", {"algo": "ppo-fc"})
    try:
        result = runner.invoke(app, ["resume", str(tmp_path / "live")])
        assert result.exit_code == 2, result.output
        assert "in use by another scalar process" in result.output
        assert len([line for line in result.output.splitlines() if line.strip()]) == 1
    finally:
        owner.release()


def test_into_a_pipe_long_lines_stay_whole():
    """nohup, CI and cluster logs: a plan longer than 80 columns is one line, not two."""
    import subprocess
    import sys

    plan = "plan: " + " → ".join(["Collect Wood(7)", "Make Wood Pickaxe(1)"] * 4)
    code = f"from scalar.cli.common import console; console.print({plan!r})"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stderr.splitlines() == [plan]


def test_a_scalar_runs_plain_progress_lines_say_how_long_is_left():
    """In a log file the SCALAR view prints plain lines; each ends with the time left at
    the current SPS, for the skill's budget and (with --total-frames) the run's."""
    import io

    from rich.console import Console

    from scalar.cli.progress import CurriculumView

    out = io.StringIO()
    record = {
        "skill": "Collect Iron",
        "plan": ["Collect Wood(9)", "Collect Iron(3)"],
        "skill_frames": 1_000_000,
        "skill_budget": 2_000_000,
        "frames": 5_000_000,
        "total_budget": 20_000_000,
        "success_rate": 0.25,
        "target_frame_fraction": 0.8,
        "sps": 5_000.0,
    }
    with CurriculumView(Console(file=out, width=60)) as view:
        view.update(record)
        view.update(record | {"skill": "Make Iron Pickaxe", "total_budget": None, "sps": 0.0})
    lines = out.getvalue().splitlines()
    assert lines[0] == "plan: Collect Wood(9) → Collect Iron(3)"
    # 1M skill frames and 15M run frames left at 5,000 SPS
    assert lines[1].endswith("total 5,000,000/20,000,000  ETA skill ≤ 3m20s, run ≤ 50m00s")
    assert lines[3].endswith("total 5,000,000  ETA ?")


def test_history_prints_both_goal_plans_each_after_its_label(tmp_path, monkeypatch):
    import scalar.algos.scalar.spec_history as study

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text('{"algo": "scalar"}')
    (run / "status.json").write_text("{}")
    plan = ["Collect Wood(3)", "Place Table(1)"]
    monkeypatch.setattr(study, "goal_plans", lambda _run: (plan, plan))
    result = runner.invoke(app, ["history", str(run)])
    assert result.exit_code == 0, result.output
    assert "goal plan with the starting KB: Collect Wood(3) -> Place Table(1)" in result.output
    assert "goal plan as trained (unchanged): Collect Wood(3) -> Place Table(1)" in result.output


def test_max_active_is_recorded_and_bounds_the_runs_routing(tmp_path, monkeypatch):
    """--max-active sets the routing bound a run compiles (default: the goal plan's
    distinct skills + 2) and config.json records it, so a resume keeps it."""
    import scalar.cli.main as main_mod
    from scalar.algos.scalar.run_config import TrainRunConfig, load_run_kb
    from scalar.algos.scalar.tasks import routing_bound

    seen = []
    monkeypatch.setattr(main_mod, "_run_curriculum", lambda cfg, run: seen.append(cfg))
    for flag, out in ((["--max-active", "7"], "wide"), ([], "default")):
        args = ["train", "--goal", "collect_stone", "--preset", "smoke", "--out"]
        result = runner.invoke(app, [*args, str(tmp_path / out), *flag])
        assert result.exit_code == 0, result.output
    wide, default = seen
    recorded = json.loads((tmp_path / "wide" / "config.json").read_text())
    assert recorded["scalar"]["max_active"] == 7
    assert TrainRunConfig.from_dict(recorded).scalar.max_active == 7
    bounds = [routing_bound(c.scalar, load_run_kb(c), c.goal, merge=True) for c in seen]
    assert [b.max_active for b in bounds] == [7, 3 + 2]


def test_a_state_change_keeps_everything_the_status_said_but_the_state(tmp_path):
    """Ctrl-C, SIGTERM or a crash rewrite status.json: frames, budgets, wall time, curves
    and the compile count stay (an interrupted diamond run had kept only two fields)."""
    from scalar.cli.common import progress_of
    from scalar.experiments.rundir import RunDir

    run = RunDir.create(tmp_path / "run", {"algo": "scalar"})
    fields = {"frames": 7, "skills_done": 2, "compilations": 1, "wall_time_s": 3.5}
    run.set_status("running", **fields, eval_points=2, error="stale")
    run.set_status("interrupted", **progress_of(run))
    assert run.status == {"state": "interrupted", **fields, "eval_points": 2}
    run.release()


def test_a_resumed_run_says_running_before_its_first_checkpoint(tmp_path, monkeypatch):
    """status.json read ``interrupted`` beside the resuming process until the first
    mid-skill checkpoint; it now says ``running`` as the curriculum starts, and keeps
    what it said of the run's progress."""
    import scalar.algos.scalar.curriculum as curriculum

    seen = []

    def interrupted(cfg, run, *args, **kwargs):
        seen.append(dict(run.status))
        run.set_status("running", frames=4096, skills_done=1)
        raise KeyboardInterrupt

    monkeypatch.setattr(curriculum, "train_scalar", interrupted)
    run = tmp_path / "run"
    args = ["train", "--goal", "collect_stone", "--preset", "smoke", "--out", str(run)]
    assert runner.invoke(app, args).exit_code == 130
    assert json.loads((run / "status.json").read_text())["state"] == "interrupted"
    assert runner.invoke(app, ["resume", str(run)]).exit_code == 130
    assert seen[1] == {"state": "running", "frames": 4096, "skills_done": 1}


def test_a_resumed_baseline_says_running_before_its_first_checkpoint(tmp_path, monkeypatch):
    import scalar.experiments.baseline as baseline

    seen = []

    def interrupted(runs, *args, **kwargs):
        seen.append(dict(runs[0][1].status))
        runs[0][1].set_status("interrupted", frames=2048, update=4)
        raise KeyboardInterrupt

    monkeypatch.setattr(baseline, "train_baseline_seeds", interrupted)
    run = tmp_path / "run"
    args = ["baseline", "ppo-fc", "--preset", "smoke", "--out", str(run)]
    assert runner.invoke(app, args).exit_code == 130
    assert runner.invoke(app, ["resume", str(run)]).exit_code == 130
    assert seen[1] == {"state": "running", "frames": 2048, "update": 4}


def test_seeds_in_one_program_are_told_to_resume_from_their_seeds_directory(tmp_path, monkeypatch):
    """Resuming one seed's directory would train it alone; the hint names the whole."""
    import scalar.experiments.baseline as baseline

    def interrupted(runs, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(baseline, "train_baseline_seeds", interrupted)
    out = tmp_path / "seeds"
    args = ["baseline", "ppo-fc", "--preset", "smoke", "--seeds", "2", "--vmap-seeds"]
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 130
    hint = " ".join(result.output.split()).split("resume with: ")[1].split()
    assert hint[:3] == ["scalar", "resume", str(out)]


def test_a_resumed_runs_eta_is_the_rate_since_it_started_not_its_earlier_frames():
    """A resumed baseline reports 600k of 1M frames at once; its ETA must come from what
    this process trains (60k frames in 60 s: 340k left is 5m40s), not from 600k in the
    first seconds (which read as minutes left for hours of work)."""
    import io

    from rich.console import Console

    from scalar.cli.progress import PlainLines

    now = [100.0]
    lines = PlainLines(Console(file=io.StringIO()), clock=lambda: now[0])
    now[0] += 30.0  # compiling
    assert lines.eta(600_000, 1_000_000) == "?"  # the first report: no rate yet
    now[0] += 60.0
    assert lines.eta(660_000, 1_000_000) == "5m40s"
    now[0] += 60.0
    assert lines.eta(660_000 + 60_000 * 6, 1_000_000) == "0m00s"  # past the total: none left
