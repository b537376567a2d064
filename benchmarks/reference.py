"""Side-by-side runs of the Craftax_Baselines reference scripts and our baselines.

The reference code (github.com/MichaelTMatthews/Craftax_Baselines: ``ppo.py``,
``ppo_rnd.py``, ``ppo_rnn.py``) is never copied here: it stays in its own checkout
(``--cb``, default /tmp/cb) and runs in its own venv (``--their-python``, default
/tmp/cbvenv/bin/python: our package plus distrax and wandb, which our venv lacks).

Subcommands::

    compare  run theirs, then ours (never at once) with matched settings; write
             OUT/summary.json and print the ours/theirs SPS ratio
    theirs   (run by ``compare`` in their venv) train one reference script
    eval     evaluate saved reference params with our protocol (their venv)

Their side runs in one of two modes:

* ``wrapper`` (default): import their module, build their ``train`` with
  ``make_train(config)``, where ``config`` comes from their own argparse parser fed
  our flags; compile it explicitly (compile time), run it with
  ``block_until_ready`` (their own printed SPS omits that, so with JAX's async
  dispatch it times little more than the compile), and save the final params
  (flax msgpack). With ``--their-log per-update`` their per-update logging hook
  (``batch_log``, normally wandb) is redirected into OUT/theirs/metrics.jsonl,
  records shaped like ours ("frames", "sps", "elapsed_s", "achievements" as rates).
* ``cli``: run ``python ppo*.py FLAGS`` unmodified; time the process; parse its
  "Time to run experiment" and "SPS:" lines; ``--save`` adds ``--use_wandb
  --save_policy`` with WANDB_MODE=offline so their orbax checkpoint lands in
  OUT/theirs/wandb/offline-run-*/files/policies/<timesteps>/default.

Our side runs ``--ours-cmd`` (default ``scalar baseline ppo-fc|ppo-rnd|ppo-rnn --env
... --frames N --preset P --num-envs N --hidden W --seed S --out OUT/ours``; every
matched setting is a template field, e.g. ``--set num_minibatches={num_minibatches}``)
with SCALAR_JAX_CACHE=off unless ``--keep-jax-cache`` (theirs has no persistent
compile cache), and reads OUT/ours/metrics.jsonl. Frames are rounded up to whole
updates so both sides run the same number (theirs floors, ours ceils).

For each side the summary has ``time_to_first_update_s`` (first record's elapsed_s),
``steady_sps`` (frames / seconds from the first record to the last, so compilation
and the first update are excluded) and the mean return and achievement rates over
the last 5 records; the printed ratio is ours/theirs ``steady_sps``. The machine
may be shared: each side also records its CPU seconds and the load average.

Example (repository root)::

    .venv/bin/python benchmarks/reference.py compare --algo ppo --num-envs 64 \\
        --frames 100000 --hidden 256 --seed 0 --out runs/ref-ppo --eval-episodes 64
    /tmp/cbvenv/bin/python benchmarks/reference.py eval --algo ppo_rnn \\
        --params runs/ref-rnn/theirs/params.msgpack --episodes 64

``their_policy`` rebuilds their network from their module and returns our ``Policy``
(``init``, ``act``), feeding it the first ``base_obs_dim`` columns of our obs; for
``ppo_rnn`` the carry is their GRU state, which our evaluation threads per episode.
"""

from __future__ import annotations

import argparse
import ast
import json
import math
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CB = Path("/tmp/cb")
DEFAULT_THEIR_PYTHON = Path("/tmp/cbvenv/bin/python")
ENV_IDS = {"classic": "Craftax-Classic-Symbolic-v1", "craftax": "Craftax-Symbolic-v1"}
ALGOS = ("ppo", "ppo_rnd", "ppo_rnn")
OUR_ALGO = {"ppo": "ppo-fc", "ppo_rnd": "ppo-rnd", "ppo_rnn": "ppo-rnn"}
PPO_KEYS = (
    "num_steps",
    "update_epochs",
    "num_minibatches",
    "lr",
    "gamma",
    "gae_lambda",
    "clip_eps",
    "ent_coef",
    "vf_coef",
    "max_grad_norm",
    "anneal_lr",
    "reset_ratio",
)
"""PPO settings both sides share; unset ones come from our preset."""
MATCHED = ("env", "num_envs", "hidden", *PPO_KEYS, "seed")
DEFAULT_OURS_CMD = (
    "{scalar} baseline {ours_algo} --env {env} --frames {frames} --preset {preset} "
    "--num-envs {num_envs} --hidden {hidden} --seed {seed} --out {out} --eval-every 0"
)
"""Ours with no curves during training: theirs evaluates nothing while it trains."""
DEFAULT_OURS_EVAL_CMD = "{scalar} eval {out} --episodes {episodes} --seed {eval_seed}"


# -- their side: flags, config, training -----------------------------------------------
def their_parser(script: Path) -> argparse.ArgumentParser:
    """Their script's own argparse parser, built by running the statements of its
    ``__main__`` block that precede ``parse_known_args`` (their file is unchanged)."""
    tree = ast.parse(script.read_text(), str(script))
    for node in tree.body:
        if (
            isinstance(node, ast.If)
            and isinstance(node.test, ast.Compare)
            and isinstance(node.test.left, ast.Name)
            and node.test.left.id == "__name__"
        ):
            body = []
            for stmt in node.body:
                if "parse_known_args" in ast.unparse(stmt):
                    break
                body.append(stmt)
            import numpy as np

            ns: dict[str, Any] = {"argparse": argparse, "np": np, "sys": sys}
            exec(compile(ast.Module(body=body, type_ignores=[]), str(script), "exec"), ns)
            return ns["parser"]
    raise RuntimeError(f"{script}: no __main__ block with an argparse parser")


def their_config(script: Path, flags: list[str]) -> dict:
    """The upper-cased config dict their ``run_ppo`` would build from ``flags``."""
    args = their_parser(script).parse_args(flags)
    if args.seed is None:
        raise ValueError("pass --seed")
    return {k.upper(): v for k, v in vars(args).items()}


def import_theirs(cb: Path, module: str):
    """Import one of their modules from the checkout (their top-level names:
    ``models``, ``wrappers``, ``logz``, ``ppo*``)."""
    import importlib

    if str(cb) not in sys.path:
        sys.path.insert(0, str(cb))
    return importlib.import_module(module)


class UpdateRecorder:
    """Stands in for their ``batch_log``: one JSON record per update, like ours."""

    def __init__(self, path: Path, frames_per_update: int):
        self.path = path
        self.fpu = frames_per_update
        self.file = path.open("w")
        self.start = time.perf_counter()
        self.last_time = self.start
        self.last_frames = 0
        self.count = 0

    def __call__(self, update_step, log: dict, config: dict) -> None:
        now = time.perf_counter()
        update = int(update_step) + 1
        frames = update * self.fpu

        def num(v):
            v = float(v)
            return None if math.isnan(v) else v

        rec: dict[str, Any] = {
            "update": update,
            "frames": frames,
            "sps": (frames - self.last_frames) / max(now - self.last_time, 1e-9),
            "elapsed_s": now - self.start,
            "return_mean": num(log["episode_return"]),
            "length_mean": num(log["episode_length"]),
        }
        ach = {k.split("/", 1)[1]: num(v) for k, v in log.items() if k.startswith("Achievements/")}
        if all(v is not None for v in ach.values()):
            rec["achievements"] = {k: v / 100.0 for k, v in ach.items()}
        for k in ("intrinsic_reward", "extrinsic_reward", "rnd_loss"):
            if k in log:
                rec[k] = num(log[k])
        self.file.write(json.dumps(rec) + "\n")
        self.file.flush()
        self.last_time, self.last_frames = now, frames
        self.count += 1

    def close(self) -> None:
        self.file.close()


def run_theirs_wrapper(algo: str, cb: Path, flags: list[str], out: Path, log: str) -> dict:
    """Train their ``algo`` in-process; returns the timing summary (see module doc)."""
    t_proc = time.perf_counter()
    import jax
    from flax import serialization

    mod = import_theirs(cb, algo)
    config = their_config(cb / f"{algo}.py", flags)
    config["NUM_REPEATS"] = 1
    recorder = None
    fpu = config["NUM_ENVS"] * config["NUM_STEPS"]
    out.mkdir(parents=True, exist_ok=True)
    if log == "per-update":
        # their per-update hook runs only when DEBUG and USE_WANDB; wandb.init is never
        # called because their run_ppo is not used, and batch_log (which would call
        # wandb.log) is replaced in their module's namespace
        config["DEBUG"], config["USE_WANDB"] = True, True
        recorder = UpdateRecorder(out / "metrics.jsonl", fpu)
        mod.batch_log = recorder
    else:
        config["USE_WANDB"] = False
    t0 = time.perf_counter()
    train = mod.make_train(config)  # adds NUM_UPDATES, MINIBATCH_SIZE
    rngs = jax.random.split(jax.random.PRNGKey(config["SEED"]), config["NUM_REPEATS"])
    compiled = jax.jit(jax.vmap(train)).lower(rngs).compile()
    t1 = time.perf_counter()
    if recorder:
        recorder.start = recorder.last_time = time.perf_counter()
    out_state = compiled(rngs)
    jax.block_until_ready(out_state)
    t2 = time.perf_counter()
    if recorder:
        recorder.close()
    frames = config["NUM_UPDATES"] * fpu
    train_state = jax.tree.map(lambda x: x[0], out_state["runner_state"][0])
    params = jax.device_get(train_state.params)
    (out / "params.msgpack").write_bytes(serialization.to_bytes(params))
    meta = {
        "algo": algo,
        "env_name": config["ENV_NAME"],
        "layer_size": config["LAYER_SIZE"],
        "frames": frames,
        "format": "flax.serialization msgpack of TrainState.params (their network)",
        "config": {k: v for k, v in config.items() if _jsonable(v)},
    }
    (out / "params.json").write_text(json.dumps(meta, indent=2))
    return {
        "mode": "wrapper",
        "frames": frames,
        "num_updates": config["NUM_UPDATES"],
        "setup_s": t0 - t_proc,
        "make_train_and_compile_s": t1 - t0,
        "run_s": t2 - t1,
        "sps_after_compile": frames / (t2 - t1),
        "sps_their_formula": config["TOTAL_TIMESTEPS"] / (t2 - t0),
        "per_update_log": log,
        "params": str(out / "params.msgpack"),
    }


def _jsonable(v) -> bool:
    try:
        json.dumps(v)
        return True
    except TypeError:
        return False


def run_theirs_cli(
    algo: str, cb: Path, python: Path, flags: list[str], out: Path, save: bool
) -> dict:
    """Run their script unmodified; time it and parse what it prints."""
    out.mkdir(parents=True, exist_ok=True)
    cmd = [str(python), str(cb / f"{algo}.py"), *flags]
    env = dict(os.environ)
    if save:
        cmd += ["--use_wandb", "--save_policy"]
        env |= {"WANDB_MODE": "offline", "WANDB_DIR": str(out), "WANDB_SILENT": "true"}
    else:
        cmd += ["--no-use_wandb"]
    rc, wall, text, stats = _run_logged(cmd, out / "stdout.log", cwd=cb, env=env)
    if rc:
        raise RuntimeError(f"their {algo}.py exited {rc}; see {out / 'stdout.log'}")
    got = {}
    for key, pat in (
        ("time_printed_s", r"Time to run experiment\s+([\d.e+-]+)"),
        ("sps_printed", r"SPS:\s+([\d.e+-]+)"),
    ):
        m = re.search(pat, text)
        got[key] = float(m.group(1)) if m else None
    ckpts = sorted(out.glob("wandb/offline-run-*/files/policies/*/default"))
    return {
        "mode": "cli",
        "cmd": shlex.join(cmd),
        "wall_s": wall,
        **stats,
        **got,
        "params": str(ckpts[-1]) if ckpts else None,
        "note": "their SPS line is TOTAL_TIMESTEPS / the time around the jitted call, "
        "which has no block_until_ready: with --no-use_wandb it is about the compile only "
        "(the run finishes at exit); with wandb's per-update callbacks it spans most of the run",
    }


# -- loading their params and acting with their networks -------------------------------
def load_their_params(path: str | Path):
    """Params from our wrapper's msgpack or from their orbax checkpoint directory."""
    path = Path(path)
    if path.is_file():
        from flax import serialization

        return serialization.msgpack_restore(path.read_bytes())
    import orbax.checkpoint as ocp

    if not (path / "_METADATA").exists() and (path / "default").is_dir():
        path = path / "default"
    return ocp.PyTreeCheckpointer().restore(str(path.resolve()))["params"]


def their_policy(algo: str, params, cb: Path = DEFAULT_CB, env_config=None):
    """Their network for ``algo`` (imported from the checkout) acting on our obs, as a
    Policy: ``init(n) -> carry``, ``act(key, obs (N, obs_dim), carry) -> (actions, carry)``.

    ``ppo`` / ``ppo_rnd`` carry ``()``; ``ppo_rnn`` carries their GRU state (N, width),
    starting from their ``ScannedRNN.initialize_carry`` (zeros) like their training.
    Their networks see only the first ``base_obs_dim`` columns (Craftax's symbolic obs).
    """
    import jax.numpy as jnp

    from scalar.envs.craftax import CraftaxEnv, EnvConfig
    from scalar.rl.algorithm import Policy

    env = CraftaxEnv(env_config or EnvConfig("classic"))
    base = env.base_obs_dim
    p = params["params"]
    in_dim, width = (int(d) for d in p["Dense_0"]["kernel"].shape)
    if in_dim != base:
        raise ValueError(f"their params take obs of {in_dim}, our base obs has {base}")
    n_act = env.num_actions
    if algo in ("ppo", "ppo_rnd"):
        if algo == "ppo":
            net = import_theirs(cb, "models.actor_critic").ActorCritic(n_act, width)
        else:
            net = import_theirs(cb, "models.rnd").ActorCriticRND(n_act, width)

        def act(key, obs, carry):
            pi = net.apply(params, obs[:, :base])[0]
            return pi.sample(seed=key), carry

        return Policy(lambda n: (), act)
    if algo == "ppo_rnn":
        mod = import_theirs(cb, "ppo_rnn")
        net = mod.ActorCriticRNN(n_act, config={"LAYER_SIZE": width})

        def init(n):
            return mod.ScannedRNN.initialize_carry(n, width)

        def act_rnn(key, obs, hidden):
            # every env plays one episode (no resets), so the reset flag stays False
            dones = jnp.zeros((1, obs.shape[0]), bool)
            hidden, pi, _ = net.apply(params, hidden, (obs[None, :, :base], dones))
            return pi.sample(seed=key)[0], hidden

        return Policy(init, act_rnn)
    raise ValueError(f"unknown algo {algo!r}")


def evaluate_policy(
    env_config, policy, name: str, episodes: int = 256, seed: int = 0, max_steps: int | None = None
):
    """Our evaluation protocol (``scalar.experiments.evaluate.evaluate``) for ``policy``."""
    from scalar.experiments.evaluate import evaluate

    return evaluate(env_config, policy, name, episodes, seed, max_steps)


# -- run records (both sides) -----------------------------------------------------------
def read_jsonl(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def summarize_records(records: list[dict], window: int = 5) -> dict:
    """Time to first update, steady SPS (first to last record) and last-window learning."""
    if not records:
        return {}
    first, last = records[0], records[-1]
    out: dict[str, Any] = {
        "updates_logged": len(records),
        "frames": last["frames"],
        "time_to_first_update_s": first["elapsed_s"],
        "elapsed_s": last["elapsed_s"],
    }
    if len(records) > 1 and last["elapsed_s"] > first["elapsed_s"]:
        sps = (last["frames"] - first["frames"]) / (last["elapsed_s"] - first["elapsed_s"])
        out["steady_sps"] = sps
        out["compile_estimate_s"] = first["elapsed_s"] - first["frames"] / sps
    tail = records[-window:]
    rets = [r["return_mean"] for r in tail if r.get("return_mean") is not None]
    if rets:
        out[f"return_mean_last{window}"] = sum(rets) / len(rets)
    achs = [r["achievements"] for r in tail if r.get("achievements")]
    if achs:
        mean = {k: sum(a.get(k, 0.0) for a in achs) / len(achs) for k in achs[0]}
        out[f"achievements_last{window}"] = dict(sorted(mean.items(), key=lambda kv: -kv[1]))
    return out


def _run_logged(cmd: list[str], log: Path, cwd: Path | None = None, env=None):
    """Run ``cmd`` with output teed into ``log``; returns (rc, wall seconds, output,
    stats): the child's CPU seconds, the 1-minute load average before and after, and the
    shares of the machine's CPU the host stole or other processes used meanwhile (this
    machine is shared, so SPS is only comparable when those are near zero)."""
    import resource

    from scalar.experiments.cpu_meter import CpuMeter, disturbed_note

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load0 = os.getloadavg()[0]
    meter = CpuMeter()
    mark = meter.start()
    t0 = time.perf_counter()
    with log.open("w") as f:
        f.write(f"$ {shlex.join(cmd)}\n")
        f.flush()
        proc = subprocess.run(cmd, cwd=cwd, env=env, stdout=f, stderr=subprocess.STDOUT)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    stats = {"cpu_s": cpu, "loadavg_1m_before": load0, "loadavg_1m_after": os.getloadavg()[0]}
    share = meter.stop(mark)
    if share is not None:
        stats["machine_cpu"] = share.to_dict()
        note = disturbed_note([share], what="run")
        if note:
            print(f"{log.name}: {note}")
    return proc.returncode, wall, log.read_text(), stats


# -- the pair: their side, then ours (shared by every reference harness) ----------------
def start_out(out: Path) -> Path:
    """``out``, created; exits if it already holds something."""
    if out.exists() and any(out.iterdir()):
        sys.exit(f"{out} exists and is not empty")
    out.mkdir(parents=True, exist_ok=True)
    return out


def host_facts() -> dict:
    return {
        "host": {"cpus": len(os.sched_getaffinity(0)), "platform": sys.platform},
        "jax_platforms": os.environ.get("JAX_PLATFORMS"),
    }


def our_env(keep_jax_cache: bool) -> dict:
    """Our side's environment: no persistent compile cache unless asked (theirs has none)."""
    env = dict(os.environ)
    if not keep_jax_cache:
        env["SCALAR_JAX_CACHE"] = "off"
    return env


def run_their_side(cmd, tdir: Path, summary: dict, write, summarize=None) -> dict:
    """Run their training in their venv; its timing.json plus summarised records.
    A failure is written into the summary, then exits."""
    rc, wall, _, stats = _run_logged(cmd, tdir / "stdout.log", env=dict(os.environ))
    if rc:
        summary["theirs"] = {"rc": rc, "wall_s": wall, **stats}
        write()
        sys.exit(f"their side failed ({rc}); see {tdir / 'stdout.log'}")
    res = json.loads((tdir / "timing.json").read_text()) | {"wall_s": wall, **stats}
    return res | (summarize or summarize_records)(read_jsonl(tdir / "metrics.jsonl"))


def run_our_side(cmd, odir: Path, log: Path, env: dict, summarize=None) -> dict:
    """Run our command; its records summarised, with status.json's compile figures."""
    print(f"[ours] {shlex.join(cmd)}")
    rc, wall, _, stats = _run_logged(cmd, log, cwd=ROOT, env=env)
    res = {"cmd": shlex.join(cmd), "rc": rc, "wall_s": wall, **stats}
    res |= (summarize or summarize_records)(read_jsonl(odir / "metrics.jsonl"))
    status = odir / "status.json"
    if status.is_file():
        st = json.loads(status.read_text())
        res |= {k: st.get(k) for k in ("compile_s", "sps_after_compile") if k in st}
    if rc:
        print(f"our side exited {rc}; see {log}")
    return res


def run_eval(cmd, report: Path, log: Path, env: dict | None = None, cwd=None) -> dict | None:
    """Run an evaluation command; the brief of the report it wrote, or None."""
    rc, *_ = _run_logged(cmd, log, cwd=cwd, env=env or dict(os.environ))
    if rc == 0 and report.is_file():
        return _eval_brief(report)
    print(f"eval exited {rc}; see {log}")
    return None


def our_eval_cmd(odir: Path, episodes: int, seed: int) -> list[str]:
    scalar = str(ROOT / ".venv" / "bin" / "scalar")
    return [scalar, "eval", str(odir), "--episodes", str(episodes), "--seed", str(seed)]


def finish_pair(summary: dict, out: Path) -> None:
    """The ours/theirs SPS ratios, the summary file and the printed comparison."""
    t, o = summary.get("theirs", {}), summary.get("ours", {})
    t_sps = t.get("steady_sps") or t.get("sps_after_compile")
    if o.get("steady_sps") and t_sps:
        summary["sps_ratio_ours_over_theirs"] = o["steady_sps"] / t_sps
    if o.get("sps_after_compile") and t.get("sps_after_compile"):
        summary["sps_after_compile_ratio_ours_over_theirs"] = (
            o["sps_after_compile"] / t["sps_after_compile"]
        )
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    _print_summary(summary)
    for side in ("theirs", "ours"):
        ev = summary.get(side, {}).get("eval")
        if ev:
            top = ", ".join(f"{k} {v:.2f}" for k, v in list(ev["achievements"].items())[:5])
            print(f"  {side:6s} eval: return {ev['return_mean']:.2f} over {ev['episodes']}; {top}")
    print(f"wrote {out / 'summary.json'}")


def add_run_args(c, env_ids=None) -> None:
    """The compare flags every harness shares: what to run and where."""
    c.add_argument("--env", default="classic", choices=list(env_ids or ENV_IDS))
    c.add_argument("--frames", type=int, required=True)
    c.add_argument("--preset", default="cpu", help="our preset; unset settings come from it")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--out", required=True)


def add_pair_args(c, eval_seed: int = 12345) -> None:
    """The compare flags every harness shares: evaluation, compile cache, which sides."""
    c.add_argument("--eval-episodes", type=int, default=0, help="0: no evaluation")
    c.add_argument("--eval-seed", type=int, default=eval_seed)
    c.add_argument(
        "--keep-jax-cache",
        action="store_true",
        help="let ours use its persistent compile cache (default off)",
    )
    c.add_argument("--skip-theirs", action="store_true")
    c.add_argument("--skip-ours", action="store_true")


def add_eval_args(e, eval_seed: int = 12345) -> None:
    """The flags of every harness's ``eval`` (their params, our protocol)."""
    e.add_argument("--env", default="classic", choices=list(ENV_IDS))
    e.add_argument("--episodes", type=int, default=256)
    e.add_argument("--seed", type=int, default=eval_seed)
    e.add_argument("--max-steps", type=int, default=None)
    e.add_argument("--out", default=None)


# -- subcommands ------------------------------------------------------------------------
def their_flags(a, frames: int) -> list[str]:
    """The flags their scripts get: our preset's PPO settings unless overridden."""
    values = {
        "env_name": ENV_IDS[a.env],
        "num_envs": a.num_envs,
        "total_timesteps": frames,
        "layer_size": a.hidden,
        "optimistic_reset_ratio": a.reset_ratio,
        "seed": a.seed,
        **{k: getattr(a, k) for k in PPO_KEYS if k not in ("anneal_lr", "reset_ratio")},
    }
    flags = [x for k, v in values.items() for x in (f"--{k}", str(v))]
    flags.append("--anneal_lr" if a.anneal_lr else "--no-anneal_lr")
    return flags + shlex.split(a.their_extra)


def our_preset(algo: str, name: str):
    """Our PPO settings for ``algo``'s preset ``name``, from the registry."""
    from scalar.algos import get_algorithm

    return get_algorithm(OUR_ALGO[algo]).preset(name)


def cmd_compare(a) -> None:
    pre = our_preset(a.algo, a.preset)
    for name in ("num_envs", "hidden", *PPO_KEYS):
        if getattr(a, name) is None:
            # reset_ratio left our PPOConfig; 16 is both sides' default
            setattr(a, name, getattr(pre, name, 16 if name == "reset_ratio" else None))
    fpu = a.num_envs * a.num_steps
    frames = -(-a.frames // fpu) * fpu  # both sides then run the same whole updates
    out = start_out(Path(a.out))
    matched = {k: getattr(a, k) for k in MATCHED}
    summary: dict[str, Any] = {
        "algo": a.algo,
        "frames": frames,
        "frames_requested": a.frames,
        "matched": matched,
        "preset": a.preset,
        **host_facts(),
    }
    mismatch = [
        k
        for k in PPO_KEYS
        if getattr(a, k) != getattr(pre, k, getattr(a, k)) and "{" + k + "}" not in a.ours_cmd
    ]
    if mismatch:
        summary["warning"] = f"ours runs preset {a.preset}'s {mismatch}, theirs the overrides"
        print("warning:", summary["warning"])
    fmt = {
        "scalar": str(ROOT / ".venv" / "bin" / "scalar"),
        "ours_algo": OUR_ALGO[a.algo],
        "frames": frames,
        "out": str(out / "ours"),
        "episodes": a.eval_episodes,
        "eval_seed": a.eval_seed,
        **matched,
        "preset": a.preset,
    }

    def write():
        (out / "summary.json").write_text(json.dumps(summary, indent=2))

    me = str(Path(__file__).resolve())
    if not a.skip_theirs:
        flags = their_flags(a, frames)
        tdir = out / "theirs"
        tdir.mkdir()
        print(f"[theirs] {a.algo}.py ({a.their_mode}) ... log: {tdir / 'stdout.log'}")
        if a.their_mode == "cli":
            res = run_theirs_cli(a.algo, a.cb, a.their_python, flags, tdir, a.save)
            res |= summarize_records(read_jsonl(tdir / "metrics.jsonl"))
        else:
            cmd = [str(a.their_python), me, "theirs", "--algo", a.algo, "--cb", str(a.cb)]
            cmd += ["--out", str(tdir), "--log", a.their_log, "--", *flags]
            res = run_their_side(cmd, tdir, summary, write)
        res["flags"] = flags
        summary["theirs"] = res
        write()
        if a.eval_episodes and res.get("params"):
            cmd = [str(a.their_python), me, "eval", "--algo", a.algo, "--cb", str(a.cb)]
            cmd += ["--params", res["params"], "--env", a.env, "--episodes", str(a.eval_episodes)]
            cmd += ["--seed", str(a.eval_seed), "--out", str(tdir / "eval.json")]
            summary["theirs"]["eval"] = run_eval(cmd, tdir / "eval.json", tdir / "eval.log")
            write()

    if not a.skip_ours:
        env = our_env(a.keep_jax_cache)
        odir = out / "ours"
        cmd = shlex.split(a.ours_cmd.format(**fmt))
        summary["ours"] = run_our_side(cmd, odir, out / "ours.log", env)
        write()
        if summary["ours"]["rc"] == 0 and a.eval_episodes:
            cmd = shlex.split(a.ours_eval_cmd.format(**fmt))
            report = odir / "eval.json"
            summary["ours"]["eval"] = run_eval(cmd, report, out / "ours-eval.log", env, ROOT)
            write()
    finish_pair(summary, out)


def _eval_brief(path: Path) -> dict:
    d = json.loads(path.read_text())
    ach = {k: v["rate"] for k, v in d.get("achievements", {}).items()}
    return {
        "episodes": d["episodes"],
        "return_mean": d["return_mean"],
        "length_mean": d["length_mean"],
        "achievements": dict(sorted(ach.items(), key=lambda kv: -kv[1])),
    }


def _print_summary(s: dict) -> None:
    print(f"\n{s['algo']}: {s['frames']:,} frames, {s['matched']}")
    for side in ("theirs", "ours"):
        r = s.get(side)
        if not r:
            continue
        bits = [f"wall {r['wall_s']:.1f}s", f"cpu {r.get('cpu_s', 0):.0f}s"]
        if "loadavg_1m_before" in r:
            bits.append(f"load {r['loadavg_1m_before']:.1f}->{r['loadavg_1m_after']:.1f}")
        for k, label in (
            ("make_train_and_compile_s", "compile"),
            ("time_to_first_update_s", "first update at"),
            ("compile_estimate_s", "compile~"),
        ):
            if r.get(k) is not None:
                bits.append(f"{label} {r[k]:.1f}s")
        for k in ("steady_sps", "sps_after_compile", "sps_printed"):
            if r.get(k) is not None:
                bits.append(f"{k} {r[k]:,.0f}")
        if r.get("return_mean_last5") is not None:
            bits.append(f"return(last5) {r['return_mean_last5']:.2f}")
        print(f"  {side:6s} " + ", ".join(bits))
    if "sps_ratio_ours_over_theirs" in s:
        print(f"  ours/theirs SPS, first record to last: {s['sps_ratio_ours_over_theirs']:.3f}")
    if "sps_after_compile_ratio_ours_over_theirs" in s:
        r = s["sps_after_compile_ratio_ours_over_theirs"]
        print(f"  ours/theirs SPS after compile, evaluation left out: {r:.3f}")


def cmd_theirs(a) -> None:
    out = Path(a.out)
    res = run_theirs_wrapper(a.algo, Path(a.cb), a.flags, out, a.log)
    (out / "timing.json").write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))


def cmd_eval(a) -> None:
    import jax

    from scalar.envs.craftax import EnvConfig

    env_config = EnvConfig(a.env)
    params = jax.tree.map(jax.numpy.asarray, load_their_params(a.params))
    policy = their_policy(a.algo, params, Path(a.cb), env_config)
    res = evaluate_policy(
        env_config, policy, f"reference-{a.algo}", a.episodes, a.seed, a.max_steps
    )
    d = res.to_dict()
    out = Path(a.out) if a.out else Path(a.params).parent / "eval.json"
    out.write_text(json.dumps(d, indent=2))
    brief = {k: d[k] for k in ("policy", "episodes", "return_mean", "length_mean", "truncated")}
    print(json.dumps(brief))
    top = sorted(d["achievements"].items(), key=lambda kv: -kv[1]["rate"])[:6]
    print("  " + ", ".join(f"{k} {v['rate']:.2f}" for k, v in top))
    print(f"wrote {out}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)

    c = sub.add_parser("compare", help="theirs then ours with matched settings")
    c.add_argument("--algo", choices=ALGOS, required=True)
    add_run_args(c)
    for name, typ in (
        ("num-envs", int),
        ("num-steps", int),
        ("update-epochs", int),
        ("num-minibatches", int),
        ("hidden", int),
        ("lr", float),
        ("gamma", float),
        ("gae-lambda", float),
        ("clip-eps", float),
        ("ent-coef", float),
        ("vf-coef", float),
        ("max-grad-norm", float),
        ("reset-ratio", int),
    ):
        c.add_argument(f"--{name}", type=typ, default=None, help="default: from --preset")
    c.add_argument("--anneal-lr", action=argparse.BooleanOptionalAction, default=None)
    c.add_argument("--cb", type=Path, default=DEFAULT_CB, help="their checkout")
    c.add_argument("--their-python", type=Path, default=DEFAULT_THEIR_PYTHON)
    c.add_argument("--their-mode", choices=["wrapper", "cli"], default="wrapper")
    c.add_argument(
        "--their-log",
        choices=["per-update", "none"],
        default="per-update",
        help="wrapper mode: per-update records via their logging hook",
    )
    c.add_argument("--their-extra", default="", help="more flags for their script")
    c.add_argument(
        "--save",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="cli mode: save their policy (offline wandb)",
    )
    c.add_argument(
        "--ours-cmd",
        default=DEFAULT_OURS_CMD,
        help="template; fields: {scalar} {ours_algo} {frames} {out} {seed} "
        "{preset} {env} and every matched setting, e.g. {num_minibatches}",
    )
    c.add_argument("--ours-eval-cmd", default=DEFAULT_OURS_EVAL_CMD)
    add_pair_args(c, eval_seed=12345)
    c.set_defaults(fn=cmd_compare)

    t = sub.add_parser("theirs", help="(their venv) train one reference script in-process")
    t.add_argument("--algo", choices=ALGOS, required=True)
    t.add_argument("--cb", default=str(DEFAULT_CB))
    t.add_argument("--out", required=True)
    t.add_argument("--log", choices=["per-update", "none"], default="per-update")
    t.add_argument("flags", nargs=argparse.REMAINDER, help="-- then their script's flags")
    t.set_defaults(fn=cmd_theirs)

    e = sub.add_parser("eval", help="(their venv) evaluate their params with our protocol")
    e.add_argument("--algo", choices=ALGOS, required=True)
    e.add_argument("--params", required=True, help="params.msgpack or orbax checkpoint dir")
    e.add_argument("--cb", default=str(DEFAULT_CB))
    add_eval_args(e, eval_seed=12345)
    e.set_defaults(fn=cmd_eval)

    a = p.parse_args()
    if a.cmd == "theirs" and a.flags[:1] == ["--"]:
        a.flags = a.flags[1:]
    a.fn(a)


if __name__ == "__main__":
    main()
