"""Side-by-side runs of Reytuag/transformerXL_PPO_JAX (GTrXL + PPO) and our ppo-trxl.

The reference code (github.com/Reytuag/transformerXL_PPO_JAX: ``trainer_PPO_trXL.py``,
``transformerXL.py``, ``rel_multi_head.py``, ``wrappers.py``) is never copied here: it
stays in its own checkout (``--trxl``, default /tmp/trxl) and runs in its own venv
(``--their-python``, default /tmp/trxlvenv/bin/python: our package plus distrax and
gymnax, which their trainer imports). The shared machinery (records, summaries,
logged subprocesses, printing, evaluation) is ``benchmarks/reference.py``'s, imported
as ``cb``.

Subcommands::

    compare  run theirs, then ours (never at once) with matched settings; write
             OUT/summary.json and print the ours/theirs SPS ratio
    theirs   (run by ``compare`` in their venv) train their single-device trainer
    eval     evaluate saved reference params with our protocol (their venv)

Their side (``theirs``): their script has no CLI, only a ``config`` dict; the base is
the dict in their ``train_PPO_trXL_pmap.py`` (their Craftax config, read with
``ast.literal_eval``, their file unchanged), with our matched settings written over
it. Their single-device ``trainer_PPO_trXL`` is imported, ``make_train(config)``
built, compiled explicitly (``jax.jit(train).lower(rng).compile()``, timed) and run
with ``block_until_ready`` (timed); the final params are written as a flax msgpack
with the network's sizes in params.json.

Patches to their code, all applied in their process at import time (none to their
files; every one is listed in timing.json and the summary):

* ``jax.tree_map = jax.tree_util.tree_map``: removed from current jax; their trainer
  and wrappers call it.
* (``--env classic``) ``craftax.craftax.envs.craftax_symbolic_env.
  CraftaxSymbolicEnvNoAutoReset`` is set to Craftax-Classic's
  ``CraftaxClassicSymbolicEnvNoAutoReset``: their ``make_train`` hard-codes full
  Craftax for ``ENV_NAME == "craftax"`` with an import inside the function, so the
  name is replaced in craftax's module, where that import reads it. Their wrappers
  (LogWrapper, OptimisticResetVecEnvWrapper with reset_ratio min(16, NUM_ENVS)) stay.
* (``--their-log per-update``, the default) the name ``jax`` in their trainer's
  namespace becomes a view of jax whose ``lax.scan``, for their ``_update_step`` body
  only, adds ``jax.debug.callback(recorder, metric, ordered=True)`` after each update
  (the metric their scan returns anyway; numerics unchanged). Their trainer has no
  logging hook, so this is what gives per-update records with real timestamps
  (OUT/theirs/metrics.jsonl, our record format) and a ``steady_sps`` measured like
  ours. With ``--their-log none`` nothing is hooked; the records are written after
  the run from the metrics their ``train`` returns, without "sps"/"elapsed_s", and
  their SPS is frames / run_s.

Their per-update metric is, for every info key, the mean over the episodes that
finished in that update (NaN when none did); achievements are Craftax's
``Achievements/<name>`` (percent) divided by 100 into rates.

Our side runs ``scalar baseline ppo-trxl --env E --frames N --preset P --num-envs N
--hidden W --seed S --out OUT/ours --log-every 1 --set key=value ...`` with every
matched setting passed by ``--set`` (SCALAR_JAX_CACHE=off unless
``--keep-jax-cache``), then ``scalar eval OUT/ours``. Frames are rounded up to whole
updates so both sides run the same number (theirs floors, ours ceils).

Matched settings (ours -> theirs): num_envs NUM_ENVS, num_steps NUM_STEPS,
update_epochs UPDATE_EPOCHS, num_minibatches NUM_MINIBATCHES, lr LR, anneal_lr
ANNEAL_LR, gamma GAMMA, gae_lambda GAE_LAMBDA, clip_eps CLIP_EPS, ent_coef ENT_COEF,
vf_coef VF_COEF, max_grad_norm MAX_GRAD_NORM, hidden hidden_layers (head width),
embed EMBED_SIZE and qkv_features, num_heads, num_layers, memory_len WINDOW_MEM,
window_grad WINDOW_GRAD, gating_bias; seed. Their heads always have two hidden
layers (ours: depth=2 is passed) and use ReLU (ACTIVATION "relu" from their config;
ours tanh); their network sees Craftax's symbolic obs, ours that plus our
nearest-instance features.

Example (repository root; the full comparison at our cpu preset)::

    .venv/bin/python benchmarks/reference_trxl.py compare --frames 2000000 \\
        --seed 0 --out runs/ref-trxl --eval-episodes 256
    /tmp/trxlvenv/bin/python benchmarks/reference_trxl.py eval \\
        --params runs/ref-trxl/theirs/params.msgpack --episodes 64

``their_policy`` rebuilds their network from their module and returns our ``Policy``;
its carry is their rollout state (memories (N, WINDOW_MEM, layers, E), mask, mask
index), advanced as their rollout advances it for an episode that never ends.
"""

from __future__ import annotations

import argparse
import ast
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reference as cb  # noqa: E402

ROOT = cb.ROOT
DEFAULT_TRXL = Path("/tmp/trxl")
DEFAULT_THEIR_PYTHON = Path("/tmp/trxlvenv/bin/python")
TRAINER = "trainer_PPO_trXL"
CONFIG_SCRIPT = "train_PPO_trXL_pmap.py"
"""Their script whose ``config`` dict (the README's Craftax config) is the base."""
OUR_ALGO = "ppo-trxl"
THEIR_KEYS: dict[str, tuple[str, ...]] = {
    "num_envs": ("NUM_ENVS",),
    "num_steps": ("NUM_STEPS",),
    "update_epochs": ("UPDATE_EPOCHS",),
    "num_minibatches": ("NUM_MINIBATCHES",),
    "lr": ("LR",),
    "anneal_lr": ("ANNEAL_LR",),
    "gamma": ("GAMMA",),
    "gae_lambda": ("GAE_LAMBDA",),
    "clip_eps": ("CLIP_EPS",),
    "ent_coef": ("ENT_COEF",),
    "vf_coef": ("VF_COEF",),
    "max_grad_norm": ("MAX_GRAD_NORM",),
    "hidden": ("hidden_layers",),
    "embed": ("EMBED_SIZE", "qkv_features"),
    "num_heads": ("num_heads",),
    "num_layers": ("num_layers",),
    "memory_len": ("WINDOW_MEM",),
    "window_grad": ("WINDOW_GRAD",),
    "gating_bias": ("gating_bias",),
}
"""Our TRXLConfig field -> their config key(s)."""
THEIR_DEPTH = 2
"""Hidden layers in each of their heads (fixed in their ActorCriticTransformer)."""
OUR_SET = tuple(k for k in THEIR_KEYS if k not in ("num_envs", "hidden")) + ("depth",)
"""Passed to ours with --set (num_envs and hidden have their own flags)."""
MATCHED = ("env", *THEIR_KEYS, "depth", "seed")

PATCH_TREE_MAP = (
    "jax.tree_map = jax.tree_util.tree_map (removed in current jax; their trainer and "
    "wrappers call it)"
)
PATCH_CLASSIC = (
    "craftax.craftax.envs.craftax_symbolic_env.CraftaxSymbolicEnvNoAutoReset = "
    "craftax.craftax_classic.envs.craftax_symbolic_env.CraftaxClassicSymbolicEnvNoAutoReset "
    "(their make_train imports the full-Craftax class inside the function when "
    "ENV_NAME == 'craftax'; replaced in craftax's module, where that import reads it)"
)
PATCH_LOG = (
    f"{TRAINER}.jax = a view of jax whose lax.scan adds jax.debug.callback(recorder, "
    "metric, ordered=True) after each _update_step (their scan's own per-update metric; "
    "numerics unchanged)"
)


# -- their side: config, patches, training ---------------------------------------------
def their_base_config(trxl: Path) -> dict:
    """The literal ``config = {...}`` of their CONFIG_SCRIPT (their file is unchanged)."""
    script = trxl / CONFIG_SCRIPT
    tree = ast.parse(script.read_text(), str(script))
    for node in tree.body:
        if (
            isinstance(node, ast.Assign)
            and len(node.targets) == 1
            and isinstance(node.targets[0], ast.Name)
            and node.targets[0].id == "config"
        ):
            return dict(ast.literal_eval(node.value))
    raise RuntimeError(f"{script}: no `config = {{...}}` literal")


def their_config(trxl: Path, values: dict, frames: int) -> dict:
    """Their config dict: their Craftax config with our matched ``values`` over it."""
    config = their_base_config(trxl)
    for ours, theirs in THEIR_KEYS.items():
        for key in theirs:
            config[key] = values[ours]
    config["TOTAL_TIMESTEPS"] = int(frames)
    config["seed"] = int(values["seed"])
    # the only ENV_NAME their trainer builds Craftax for (Classic via the patch)
    config["ENV_NAME"] = "craftax"
    return config


def patch_tree_map(jax) -> list[str]:
    if not hasattr(jax, "tree_map"):
        jax.tree_map = jax.tree_util.tree_map
        return [PATCH_TREE_MAP]
    return []


def patch_env(env: str) -> list[str]:
    """Make their ``ENV_NAME == "craftax"`` branch build ``env``."""
    if env == "craftax":
        return []
    if env != "classic":
        raise ValueError(f"unknown env {env!r}")
    import craftax.craftax.envs.craftax_symbolic_env as full
    from craftax.craftax_classic.envs.craftax_symbolic_env import (
        CraftaxClassicSymbolicEnvNoAutoReset,
    )

    full.CraftaxSymbolicEnvNoAutoReset = CraftaxClassicSymbolicEnvNoAutoReset
    return [PATCH_CLASSIC]


class _View:
    """Attribute access falls through to ``base`` except for the given overrides."""

    def __init__(self, base, **overrides):
        self._base = base
        vars(self).update(overrides)

    def __getattr__(self, name):
        return getattr(self._base, name)


def hook_updates(mod, on_update) -> list[str]:
    """Call ``on_update(metric)`` on the host after each of their updates (see doc)."""
    real = mod.jax

    def scan(f, init, xs=None, length=None, *args, **kwargs):
        if getattr(f, "__name__", None) == "_update_step":
            body = f

            def f(carry, x):
                carry, metric = body(carry, x)
                real.debug.callback(on_update, metric, ordered=True)
                return carry, metric

        return real.lax.scan(f, init, xs, length, *args, **kwargs)

    mod.jax = _View(real, lax=_View(real.lax, scan=scan))
    return [PATCH_LOG]


def their_log(metric: dict) -> dict:
    """Their per-update metric as the ``log`` dict ``cb.UpdateRecorder`` reads."""
    log = {
        "episode_return": metric["returned_episode_returns"],
        "episode_length": metric["returned_episode_lengths"],
    }
    log.update({k: v for k, v in metric.items() if k.startswith("Achievements/")})
    return log


def network_meta(config: dict, num_actions: int, obs_dim: int) -> dict:
    """What ``their_policy`` needs to rebuild their ActorCriticTransformer."""
    return {
        "network": {
            "action_dim": num_actions,
            "activation": config["ACTIVATION"],
            "hidden_layers": config["hidden_layers"],
            "encoder_size": config["EMBED_SIZE"],
            "num_heads": config["num_heads"],
            "qkv_features": config["qkv_features"],
            "num_layers": config["num_layers"],
            "gating": config["gating"],
            "gating_bias": config["gating_bias"],
        },
        "window_mem": config["WINDOW_MEM"],
        "obs_dim": obs_dim,
    }


def run_theirs(trxl: Path, config: dict, env: str, out: Path, log: str) -> dict:
    """Train their trainer in-process; returns the timing summary (see module doc)."""
    t_proc = time.perf_counter()
    import jax
    from flax import serialization

    patches = patch_tree_map(jax) + patch_env(env)
    mod = cb.import_theirs(trxl, TRAINER)
    config = dict(config)
    fpu = config["NUM_ENVS"] * config["NUM_STEPS"]
    out.mkdir(parents=True, exist_ok=True)
    recorder = cb.UpdateRecorder(out / "metrics.jsonl", fpu)
    if log == "per-update":
        patches += hook_updates(mod, lambda m: recorder(recorder.count, their_log(m), config))
    t0 = time.perf_counter()
    train = mod.make_train(config)  # adds NUM_UPDATES, MINIBATCH_SIZE
    rng = jax.random.PRNGKey(config["seed"])
    compiled = jax.jit(train).lower(rng).compile()
    t1 = time.perf_counter()
    recorder.start = recorder.last_time = time.perf_counter()
    result = compiled(rng)
    jax.block_until_ready(result)
    t2 = time.perf_counter()
    if log != "per-update":  # records from the metrics their train returns
        metrics = jax.device_get(result["metrics"])
        for u in range(config["NUM_UPDATES"]):
            recorder(u, their_log({k: v[u] for k, v in metrics.items()}), config)
    recorder.close()
    if log != "per-update":
        records = [
            r | {"sps": None, "elapsed_s": None} for r in cb.read_jsonl(out / "metrics.jsonl")
        ]
        (out / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    frames = config["NUM_UPDATES"] * fpu
    params = jax.device_get(result["runner_state"][0].params)
    (out / "params.msgpack").write_bytes(serialization.to_bytes(params))
    kernel = params["params"]["transformer"]["encoder"]["kernel"]
    head = params["params"]["actor_out"]["kernel"]
    meta = {
        "algo": "transformerXL_PPO_JAX",
        "env": env,
        "frames": frames,
        "format": "flax.serialization msgpack of TrainState.params (their network)",
        **network_meta(config, int(head.shape[-1]), int(kernel.shape[0])),
        "patches": patches,
        "config": {k: v for k, v in config.items() if cb._jsonable(v)},
    }
    (out / "params.json").write_text(json.dumps(meta, indent=2))
    return {
        "mode": "wrapper",
        "trainer": TRAINER,
        "frames": frames,
        "num_updates": config["NUM_UPDATES"],
        "setup_s": t0 - t_proc,
        "make_train_and_compile_s": t1 - t0,
        "run_s": t2 - t1,
        "sps_after_compile": frames / (t2 - t1),
        "per_update_log": log,
        "patches": patches,
        "params": str(out / "params.msgpack"),
    }


# -- acting with their network ----------------------------------------------------------
def their_policy(params, meta: dict, trxl: Path = DEFAULT_TRXL, env_config=None):
    """Their network (imported from the checkout) acting on our obs, as a Policy.

    The carry is their rollout's per-env state: memories (N, M, layers, E) of each
    layer's inputs at the last M steps, the attention mask (N, heads, 1, M + 1) and the
    mask index, starting as their training starts them (zeros, no key visible, M + 1).
    Each step does what their rollout does for an env whose episode has not ended:
    the index moves one slot left, the mask gains it, their ``model_forward_eval``
    acts, and the step's layer inputs are pushed into the memories.
    Their network sees only the first ``base_obs_dim`` columns (Craftax's symbolic obs).
    """
    import jax
    import jax.numpy as jnp

    from scalar.envs.craftax import CraftaxEnv, EnvConfig
    from scalar.rl.algorithm import Policy

    patch_tree_map(jax)
    mod = cb.import_theirs(trxl, TRAINER)
    env = CraftaxEnv(env_config or EnvConfig("classic"))
    base = env.base_obs_dim
    in_dim = int(params["params"]["transformer"]["encoder"]["kernel"].shape[0])
    if in_dim != base:
        raise ValueError(f"their params take obs of {in_dim}, our base obs has {base}")
    kw = dict(meta["network"])
    if kw["action_dim"] != env.num_actions:
        raise ValueError(
            f"their params act in {kw['action_dim']} actions, env has {env.num_actions}"
        )
    net = mod.ActorCriticTransformer(**kw)
    m, layers, e, heads = meta["window_mem"], kw["num_layers"], kw["encoder_size"], kw["num_heads"]

    def init(n):
        if n < 2:  # their forward_eval squeezes the output, dropping a batch of 1
            raise ValueError("their network needs at least 2 envs at once")
        return (
            jnp.zeros((n, m, layers, e)),
            jnp.zeros((n, heads, 1, m + 1), bool),
            jnp.full((n,), m + 1, jnp.int32),
        )

    def act(key, obs, carry):
        memories, mask, idx = carry
        idx = jnp.clip(idx - 1, 0, m)  # episodes never restart in evaluation
        mask = mask | jax.nn.one_hot(idx, m + 1, dtype=bool)[:, None, None, :]
        pi, _, mem_out = net.apply(
            params, memories, obs[:, :base], mask, method="model_forward_eval"
        )
        memories = jnp.roll(memories, -1, axis=1).at[:, -1].set(mem_out)
        return pi.sample(seed=key), (memories, mask, idx)

    return Policy(init, act)


# -- subcommands ------------------------------------------------------------------------
def summarize(records: list[dict]) -> dict:
    """``cb.summarize_records``; records without timestamps give learning only."""
    if records and records[0].get("elapsed_s") is None:
        res = cb.summarize_records([r | {"elapsed_s": 0.0} for r in records])
        for k in ("time_to_first_update_s", "elapsed_s"):
            res.pop(k, None)
        return res
    return cb.summarize_records(records)


def _set_value(v) -> str:
    return str(v).lower() if isinstance(v, bool) else str(v)


def our_command(a, frames: int, out: Path) -> list[str]:
    cmd = [
        str(ROOT / ".venv" / "bin" / "scalar"),
        "baseline",
        OUR_ALGO,
        "--env",
        a.env,
        "--frames",
        str(frames),
        "--preset",
        a.preset,
        "--num-envs",
        str(a.num_envs),
        "--hidden",
        str(a.hidden),
        "--seed",
        str(a.seed),
        "--out",
        str(out),
        "--log-every",
        "1",
    ]
    if a.ours_checkpoint_every:
        cmd += ["--checkpoint-every", str(a.ours_checkpoint_every)]
    for k in OUR_SET:
        cmd += ["--set", f"{k}={_set_value(getattr(a, k))}"]
    return cmd + shlex.split(a.ours_extra)


def _check(a) -> None:
    problems = []
    if a.num_steps % a.window_grad:
        problems.append(f"window_grad {a.window_grad} must divide num_steps {a.num_steps}")
    if a.embed % a.num_heads:
        problems.append(f"num_heads {a.num_heads} must divide embed {a.embed}")
    if a.num_heads < 2:  # their rollout squeezes the mask's head axis away otherwise
        problems.append("their trainer needs num_heads >= 2")
    if a.num_envs % a.num_minibatches:
        problems.append(f"num_minibatches {a.num_minibatches} must divide num_envs {a.num_envs}")
    if a.num_envs % min(16, a.num_envs):
        problems.append(f"num_envs {a.num_envs} must be a multiple of 16 (their reset ratio)")
    if a.depth != THEIR_DEPTH:
        problems.append(f"their heads have {THEIR_DEPTH} hidden layers; got depth {a.depth}")
    if problems:
        sys.exit("; ".join(problems))


def cmd_compare(a) -> None:
    from scalar.algos import get_algorithm

    pre = get_algorithm(OUR_ALGO).preset(a.preset)
    for name in THEIR_KEYS:
        if getattr(a, name) is None:
            setattr(a, name, getattr(pre, name))
    a.depth = THEIR_DEPTH
    _check(a)
    fpu = a.num_envs * a.num_steps
    frames = -(-a.frames // fpu) * fpu  # both sides then run the same whole updates
    out = cb.start_out(Path(a.out))
    matched = {k: getattr(a, k) for k in MATCHED}
    summary: dict[str, Any] = {
        "algo": OUR_ALGO,
        "reference": "Reytuag/transformerXL_PPO_JAX " + TRAINER,
        "frames": frames,
        "frames_requested": a.frames,
        "matched": matched,
        "preset": a.preset,
        "unmatched": {
            "heads_activation": "theirs relu (ACTIVATION), ours tanh",
            "obs": "theirs Craftax symbolic obs, ours that plus our nearest-instance features",
            "reset_ratio": f"theirs min(16, NUM_ENVS) = {min(16, a.num_envs)}, "
            "ours EnvConfig.reset_ratio (16)",
        },
        **cb.host_facts(),
    }

    def write():
        (out / "summary.json").write_text(json.dumps(summary, indent=2))

    me = str(Path(__file__).resolve())
    if not a.skip_theirs:
        if not a.their_python.exists():
            sys.exit(
                f"{a.their_python} missing; make it with: python3 -m venv /tmp/trxlvenv && "
                "/tmp/trxlvenv/bin/pip install -e . distrax gymnax"
            )
        tdir = out / "theirs"
        tdir.mkdir()
        config = their_config(a.trxl, matched, frames)
        (tdir / "config.json").write_text(json.dumps(config, indent=2))
        print(f"[theirs] {TRAINER} ... log: {tdir / 'stdout.log'}")
        cmd = [str(a.their_python), me, "theirs", "--trxl", str(a.trxl)]
        cmd += ["--config", str(tdir / "config.json"), "--env", a.env, "--out", str(tdir)]
        cmd += ["--log", a.their_log]
        res = cb.run_their_side(cmd, tdir, summary, write, summarize)
        res["config"] = config
        summary["theirs"] = res
        summary["patches"] = res.get("patches", [])
        write()
        if a.eval_episodes and res.get("params"):
            cmd = [str(a.their_python), me, "eval", "--trxl", str(a.trxl)]
            cmd += ["--params", res["params"], "--env", a.env]
            cmd += ["--episodes", str(a.eval_episodes), "--seed", str(a.eval_seed)]
            cmd += ["--out", str(tdir / "eval.json")]
            summary["theirs"]["eval"] = cb.run_eval(cmd, tdir / "eval.json", tdir / "eval.log")
            write()

    if not a.skip_ours:
        env = cb.our_env(a.keep_jax_cache)
        odir = out / "ours"
        summary["ours"] = cb.run_our_side(
            our_command(a, frames, odir), odir, out / "ours.log", env, summarize
        )
        write()
        if summary["ours"]["rc"] == 0 and a.eval_episodes:
            cmd = cb.our_eval_cmd(odir, a.eval_episodes, a.eval_seed)
            report = odir / "eval.json"
            summary["ours"]["eval"] = cb.run_eval(cmd, report, out / "ours-eval.log", env, cb.ROOT)
            write()
    cb.finish_pair(summary, out)


def cmd_theirs(a) -> None:
    out = Path(a.out)
    config = json.loads(Path(a.config).read_text())
    res = run_theirs(Path(a.trxl), config, a.env, out, a.log)
    (out / "timing.json").write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))


def cmd_eval(a) -> None:
    import jax

    from scalar.envs.craftax import EnvConfig

    env_config = EnvConfig(a.env)
    params = jax.tree.map(jax.numpy.asarray, cb.load_their_params(a.params))
    meta_path = Path(a.meta) if a.meta else Path(a.params).with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    policy = their_policy(params, meta, Path(a.trxl), env_config)
    res = cb.evaluate_policy(
        env_config, policy, "reference-transformerXL_PPO_JAX", a.episodes, a.seed, a.max_steps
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
    cb.add_run_args(c)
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
        ("embed", int),
        ("num-heads", int),
        ("num-layers", int),
        ("memory-len", int),
        ("window-grad", int),
        ("gating-bias", float),
    ):
        c.add_argument(f"--{name}", type=typ, default=None, help="default: from --preset")
    c.add_argument("--anneal-lr", action=argparse.BooleanOptionalAction, default=None)
    c.add_argument("--trxl", type=Path, default=DEFAULT_TRXL, help="their checkout")
    c.add_argument("--their-python", type=Path, default=DEFAULT_THEIR_PYTHON)
    c.add_argument(
        "--their-log",
        choices=["per-update", "none"],
        default="per-update",
        help="per-update: records via a debug callback after each of their updates; "
        "none: records from their returned metrics, SPS from the run's wall time",
    )
    c.add_argument("--ours-extra", default="", help="more flags for `scalar baseline`")
    c.add_argument(
        "--ours-checkpoint-every",
        type=int,
        default=1_000_000,
        help="our --checkpoint-every (default: only the final checkpoint; theirs saves "
        "nothing mid-run); 0: our default",
    )
    cb.add_pair_args(c, eval_seed=12345)
    c.set_defaults(fn=cmd_compare)

    t = sub.add_parser("theirs", help="(their venv) train their trainer in-process")
    t.add_argument("--trxl", default=str(DEFAULT_TRXL))
    t.add_argument("--config", required=True, help="their config dict as JSON")
    t.add_argument("--env", default="classic", choices=list(cb.ENV_IDS))
    t.add_argument("--out", required=True)
    t.add_argument("--log", choices=["per-update", "none"], default="per-update")
    t.set_defaults(fn=cmd_theirs)

    e = sub.add_parser("eval", help="(their venv) evaluate their params with our protocol")
    e.add_argument("--params", required=True, help="params.msgpack from `theirs`")
    e.add_argument("--meta", default=None, help="default: params.json beside --params")
    e.add_argument("--trxl", default=str(DEFAULT_TRXL))
    cb.add_eval_args(e, eval_seed=12345)
    e.set_defaults(fn=cmd_eval)

    a = p.parse_args()
    a.fn(a)


if __name__ == "__main__":
    main()
