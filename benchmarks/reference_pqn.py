"""Side-by-side runs of purejaxql's PQN scripts and our PQN baselines on Craftax.

The reference code (github.com/mttga/purejaxql: ``purejaxql/pqn_craftax.py`` and
``purejaxql/pqn_rnn_craftax.py``) is never copied here: it stays in its own checkout
(``--pjq``, default /tmp/pjq) and runs in its own venv (``--their-python``, default
/tmp/pjqvenv/bin/python: our package plus hydra-core, omegaconf, safetensors and
wandb, which their modules import). The shared machinery (records, summaries, logged
subprocesses, printing) is ``benchmarks/reference.py``'s, imported as ``cb``.

Subcommands::

    compare  run theirs, then ours (never at once) with matched settings; write
             OUT/summary.json and print the ours/theirs SPS ratio
    theirs   (run by ``compare`` in their venv) train one purejaxql script in-process
    eval     evaluate saved purejaxql params with our protocol (their venv)

Their side (``theirs``): the config is built as their hydra entry would build it
(``config.yaml`` with ``alg/<script>.yaml`` composed under ``alg``, then ``alg``
merged into the top level as their ``single_run`` does), with our matched settings
applied on top. Their module is imported and ``make_train(config)`` built, compiled
explicitly (``jax.jit(jax.vmap(train)).lower(rngs).compile()``, as their main jits
it, with NUM_SEEDS=1) and run with ``block_until_ready``; the final ``params`` and
``batch_stats`` (their BatchRenorm moments, which their own SAVE_PATH does not save)
are written as a flax msgpack. Their per-update metrics reach wandb only through a
``jax.debug.callback`` compiled in when WANDB_MODE != "disabled"; the wrapper sets
WANDB_MODE=offline and WANDB_LOG_INTERVAL=1 and replaces the name ``wandb`` in their
module's namespace with :class:`WandbRecorder` (``wandb.init`` is never called,
their ``single_run`` is not used), which writes OUT/theirs/metrics.jsonl in our
record format. The callback fires on every update whatever the interval (the
interval is tested inside it, on the host), so interval 1 costs no more than their
default; the recorder writes one record per ``--log-every`` updates (the same
cadence as ours, by default our CLI's: about every 16k frames), averaging the
updates in between. Their per-update episode values are means over the
episodes that finished in that update (NaN when none did); a record averages the
non-NaN ones, one weight per update. Achievements come from Craftax's info
``Achievements/<name>`` (percent of finished episodes), kept by LOG_ACHIEVEMENTS and
divided by 100 into rates.

Our side runs ``scalar baseline pqn|pqn-rnn --env E --frames N --preset P
--num-envs N --hidden W --seed S --out OUT/ours --log-every U --set key=value ...``
with every matched setting passed by ``--set`` (so both sides run the same values
whatever our preset says), with SCALAR_JAX_CACHE=off unless ``--keep-jax-cache``,
then ``scalar eval OUT/ours``. Frames are rounded up to whole updates so both sides run the same
number (theirs floors, ours ceils).

Matched settings (ours -> theirs): num_envs NUM_ENVS, num_steps NUM_STEPS,
update_epochs NUM_EPOCHS, num_minibatches NUM_MINIBATCHES, hidden HIDDEN_SIZE, depth
NUM_LAYERS, norm NORM_TYPE (batch_renorm -> batch_norm, i.e. their BatchRenorm;
layer_norm; none), norm_input NORM_INPUT, lr LR, anneal_lr LR_LINEAR_DECAY, gamma
GAMMA, q_lambda LAMBDA (pqn: also Q_LAMBDA = lambda > 0, since our PQN uses the
rollout's Q(lambda) targets exactly when lambda > 0), eps_start/eps_finish/eps_decay
EPS_*, max_grad_norm MAX_GRAD_NORM; frames TOTAL_TIMESTEPS and TOTAL_TIMESTEPS_DECAY;
seed SEED. Unset ones come from our ``--preset``.

Their network sees Craftax's symbolic observation; ours trains on it plus our nearest-
instance features. ``their_policy`` rebuilds their Q-network from their module and
acts greedily (their EPS_TEST is 0) with running-average norms (``train=False``) on
the first ``base_obs_dim`` columns of our obs; for pqn-rnn the carry is their LSTM
state and the last action, and their reset flag stays False (every evaluation env
plays one episode).

Example (repository root)::

    .venv/bin/python benchmarks/reference_pqn.py compare --algo pqn --frames 1998848 \\
        --seed 0 --out runs/ref-pqn --eval-episodes 256
    /tmp/pjqvenv/bin/python benchmarks/reference_pqn.py eval --algo pqn \\
        --params runs/ref-pqn/theirs/params.msgpack --episodes 64
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reference as cb  # noqa: E402  (benchmarks/reference.py)

ROOT = cb.ROOT
DEFAULT_PJQ = Path("/tmp/pjq")
DEFAULT_THEIR_PYTHON = Path("/tmp/pjqvenv/bin/python")
ENV_IDS = cb.ENV_IDS
ALGOS = ("pqn", "pqn-rnn")
THEIR_SCRIPT = {"pqn": "pqn_craftax", "pqn-rnn": "pqn_rnn_craftax"}
KEYS = (
    "num_envs",
    "num_steps",
    "update_epochs",
    "num_minibatches",
    "hidden",
    "depth",
    "norm",
    "norm_input",
    "lr",
    "anneal_lr",
    "gamma",
    "q_lambda",
    "eps_start",
    "eps_finish",
    "eps_decay",
    "max_grad_norm",
)
"""Our QConfig fields both sides get; unset ones come from our preset."""
NORM_TO_THEIRS = {"batch_renorm": "batch_norm", "layer_norm": "layer_norm", "none": "none"}
PATCHES: list[str] = []
"""Compatibility patches applied to their modules at import (recorded in timing.json)."""


# -- their side: config, recorder, training -----------------------------------------------
def their_config(
    algo: str, pjq: Path, env: str, frames: int, seed: int, s: dict, log: bool
) -> dict:
    """The dict their ``single_run`` would train with, plus our matched settings."""
    from omegaconf import OmegaConf

    cfg_dir = pjq / "purejaxql" / "config"
    base = OmegaConf.load(cfg_dir / "config.yaml")
    alg = OmegaConf.load(cfg_dir / "alg" / f"{THEIR_SCRIPT[algo]}.yaml")
    # `+alg=<name>` composes the group file under the `alg` key (next to the
    # WANDB_LOG_ALL_SEEDS already there); their main then calls to_container
    config = OmegaConf.to_container(OmegaConf.merge(base, {"alg": alg}))
    config = {**config, **config["alg"]}  # what their single_run does first
    config.update(
        ENV_NAME=ENV_IDS[env],
        TOTAL_TIMESTEPS=int(frames),
        TOTAL_TIMESTEPS_DECAY=int(frames),
        NUM_ENVS=int(s["num_envs"]),
        NUM_STEPS=int(s["num_steps"]),
        NUM_EPOCHS=int(s["update_epochs"]),
        NUM_MINIBATCHES=int(s["num_minibatches"]),
        HIDDEN_SIZE=int(s["hidden"]),
        NUM_LAYERS=int(s["depth"]),
        NORM_TYPE=NORM_TO_THEIRS[s["norm"]],
        NORM_INPUT=bool(s["norm_input"]),
        LR=float(s["lr"]),
        LR_LINEAR_DECAY=bool(s["anneal_lr"]),
        MAX_GRAD_NORM=float(s["max_grad_norm"]),
        GAMMA=float(s["gamma"]),
        LAMBDA=float(s["q_lambda"]),
        EPS_START=float(s["eps_start"]),
        EPS_FINISH=float(s["eps_finish"]),
        EPS_DECAY=float(s["eps_decay"]),
        SEED=int(seed),
        NUM_SEEDS=1,
        LOG_ACHIEVEMENTS=True,
        TEST_DURING_TRAINING=False,
        SAVE_PATH=None,
        # a non-"disabled" mode compiles their jax.debug.callback in; wandb itself is
        # replaced by WandbRecorder, so nothing is written offline either
        WANDB_MODE="offline" if log else "disabled",
        WANDB_LOG_INTERVAL=1,
    )
    if algo == "pqn":
        config["Q_LAMBDA"] = float(s["q_lambda"]) > 0
    return config


def import_theirs(pjq: Path, algo: str):
    """Their script as a module (``purejaxql.pqn_craftax`` / ``purejaxql.pqn_rnn_craftax``)."""
    if str(pjq) not in sys.path:
        sys.path.insert(0, str(pjq))
    return importlib.import_module(f"purejaxql.{THEIR_SCRIPT[algo]}")


def _scalar(v) -> float | None:
    import numpy as np

    a = np.asarray(v)
    if a.size == 0 or not np.issubdtype(a.dtype, np.number) and a.dtype != bool:
        return None
    x = float(a.reshape(-1)[0])  # NUM_SEEDS is 1
    return None if math.isnan(x) else x


class WandbRecorder(cb.UpdateRecorder):
    """Stands in for ``wandb`` in their module: ``log(metrics, step=...)`` is called once
    per update by their callback; one record (our format) per ``every`` updates."""

    EPISODE_KEYS = {
        "returned_episode_returns": "return_mean",
        "returned_episode_lengths": "length_mean",
    }
    LOSS_KEYS = {"td_loss": "td", "qvals": "q_taken"}

    def __init__(self, path: Path, frames_per_update: int, every: int, num_updates: int):
        super().__init__(path, frames_per_update)
        self.every = max(1, every)
        self.num_updates = num_updates
        self._window()

    def _window(self) -> None:
        self.sums: dict[str, float] = {}
        self.counts: dict[str, int] = {}
        self.pending = 0
        self.last_update = 0

    def log(self, metrics: dict, step=None, **_) -> None:
        values = {k: _scalar(v) for k, v in metrics.items()}
        for k, v in values.items():
            if v is not None:
                self.sums[k] = self.sums.get(k, 0.0) + v
                self.counts[k] = self.counts.get(k, 0) + 1
        update = int(values.get("update_steps") or (self.last_update + 1))
        self.last_update = update
        self.pending += 1
        if update % self.every == 0 or update >= self.num_updates:
            self.emit()

    def mean(self, key: str) -> float | None:
        n = self.counts.get(key, 0)
        return self.sums[key] / n if n else None

    def emit(self) -> None:
        if not self.pending:
            return
        now = time.perf_counter()
        frames = self.last_update * self.fpu
        rec: dict[str, Any] = {
            "update": self.last_update,
            "frames": frames,
            "sps": (frames - self.last_frames) / max(now - self.last_time, 1e-9),
            "elapsed_s": now - self.start,
            "updates_averaged": self.pending,
            "updates_with_episodes": self.counts.get("returned_episode_returns", 0),
        }
        for theirs, ours in self.EPISODE_KEYS.items():
            rec[ours] = self.mean(theirs)
        ach = {
            k.split("/", 1)[1].lower(): self.mean(k)
            for k in self.sums
            if k.startswith("Achievements/")
        }
        if ach and all(v is not None for v in ach.values()):
            rec["achievements"] = {k: v / 100.0 for k, v in ach.items()}  # percent -> rate
        rec["loss"] = {ours: self.mean(k) for k, ours in self.LOSS_KEYS.items()}
        self.file.write(json.dumps(rec) + "\n")
        self.file.flush()
        self.last_time, self.last_frames = now, frames
        self.count += 1
        self._window()

    def close(self) -> None:
        self.emit()
        super().close()


def network_meta(config: dict) -> dict:
    """What ``their_network`` needs to rebuild their Q-network."""
    return {
        "hidden_size": config["HIDDEN_SIZE"],
        "num_layers": config["NUM_LAYERS"],
        "norm_type": config["NORM_TYPE"],
        "norm_input": config["NORM_INPUT"],
        "num_rnn_layers": config.get("NUM_RNN_LAYERS", 1),
        "add_last_action": config.get("ADD_LAST_ACTION", False),
    }


def run_theirs(a) -> dict:
    """Train their ``a.algo`` in-process; returns the timing summary (see module doc)."""
    t_proc = time.perf_counter()
    import jax
    from flax import serialization

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    mod = import_theirs(Path(a.pjq), a.algo)
    settings = json.loads(a.settings)
    log = a.log == "per-update"
    config = their_config(a.algo, Path(a.pjq), a.env, a.frames, a.seed, settings, log)
    fpu = config["NUM_ENVS"] * config["NUM_STEPS"]
    num_updates = config["TOTAL_TIMESTEPS"] // config["NUM_STEPS"] // config["NUM_ENVS"]
    recorder = None
    if log:
        recorder = WandbRecorder(out / "metrics.jsonl", fpu, a.record_every, num_updates)
        mod.wandb = recorder  # their callback calls wandb.log(metrics, step=...)
    t0 = time.perf_counter()
    train = mod.make_train(config)  # adds NUM_UPDATES, NUM_UPDATES_DECAY
    rngs = jax.random.split(jax.random.PRNGKey(config["SEED"]), config["NUM_SEEDS"])
    compiled = jax.jit(jax.vmap(train)).lower(rngs).compile()
    t1 = time.perf_counter()
    if recorder:
        recorder.start = recorder.last_time = time.perf_counter()
    outs = compiled(rngs)
    jax.block_until_ready(outs)
    jax.effects_barrier()  # every host callback has run
    t2 = time.perf_counter()
    if recorder:
        recorder.close()
    assert config["NUM_UPDATES"] == num_updates
    frames = num_updates * fpu
    train_state = jax.tree.map(lambda x: x[0], outs["runner_state"][0])
    variables = jax.device_get(
        {"params": train_state.params, "batch_stats": train_state.batch_stats}
    )
    (out / "params.msgpack").write_bytes(serialization.to_bytes(variables))
    meta = {
        "algo": a.algo,
        "script": f"purejaxql/{THEIR_SCRIPT[a.algo]}.py",
        "env_name": config["ENV_NAME"],
        "network": network_meta(config),
        "frames": frames,
        "format": "flax.serialization msgpack of {params, batch_stats} (their network)",
        "config": {k: v for k, v in config.items() if cb._jsonable(v)},
    }
    (out / "params.json").write_text(json.dumps(meta, indent=2))
    res = {
        "mode": "wrapper",
        "script": meta["script"],
        "frames": frames,
        "num_updates": num_updates,
        "setup_s": t0 - t_proc,
        "make_train_and_compile_s": t1 - t0,
        "run_s": t2 - t1,
        "sps_after_compile": frames / (t2 - t1),
        "per_update_log": a.log,
        "record_every_updates": recorder.every if recorder else None,
        "patches": PATCHES,
        "params": str(out / "params.msgpack"),
    }
    if a.algo == "pqn-rnn":
        # before the first update their envs take MEMORY_WINDOW + NUM_STEPS random
        # steps (counted neither in TOTAL_TIMESTEPS nor here; inside run_s)
        res["uncounted_warmup_frames"] = (config["MEMORY_WINDOW"] + config["NUM_STEPS"]) * config[
            "NUM_ENVS"
        ]
    return res


# -- their network as our Policy ----------------------------------------------------------
def their_policy(algo: str, variables, pjq: Path, meta: dict, env_config=None):
    """Their Q-network for ``algo`` (imported from the checkout), greedy with
    running-average norms, acting on our obs as a Policy (``init``, ``act``)."""
    import jax.numpy as jnp

    from scalar.envs.craftax import CraftaxEnv, EnvConfig
    from scalar.rl.algorithm import Policy

    env = CraftaxEnv(env_config or EnvConfig("classic"))
    base = env.base_obs_dim
    in_dim = int(variables["params"]["Dense_0"]["kernel"].shape[0])
    if in_dim != base:
        raise ValueError(f"their params take obs of {in_dim}, our base obs has {base}")
    mod = import_theirs(pjq, algo)
    n = meta["network"]
    if algo == "pqn":
        net = mod.QNetwork(
            action_dim=env.num_actions,
            hidden_size=n["hidden_size"],
            num_layers=n["num_layers"],
            norm_type=n["norm_type"],
            norm_input=n["norm_input"],
        )

        def act(key, obs, carry):
            q = net.apply(variables, obs[:, :base], train=False)
            return jnp.argmax(q, axis=-1).astype(jnp.int32), carry

        return Policy(lambda num: (), act)
    net = mod.RNNQNetwork(
        action_dim=env.num_actions,
        hidden_size=n["hidden_size"],
        num_layers=n["num_layers"],
        num_rnn_layers=n["num_rnn_layers"],
        norm_input=n["norm_input"],
        norm_type=n["norm_type"],
        add_last_action=n["add_last_action"],
    )

    def init(num):  # their rollout's start: zero LSTM state, last action 0
        return net.initialize_carry(num), jnp.zeros((num,), jnp.int32)

    def act_rnn(key, obs, carry):
        hidden, last_action = carry
        done = jnp.zeros((1, obs.shape[0]), bool)  # one episode per env: never reset
        hidden, q = net.apply(
            variables, hidden, obs[None, :, :base], done, last_action[None], train=False
        )
        action = jnp.argmax(q[0], axis=-1).astype(jnp.int32)
        return action, (hidden, action)

    return Policy(init, act_rnn)


# -- subcommands ----------------------------------------------------------------------------
def our_preset(algo: str, name: str):
    from scalar.algos import get_algorithm

    return get_algorithm(algo).preset(name)


def our_log_frames() -> int:
    """Frames between our CLI's metric records by default."""
    try:
        from scalar.cli.runs_cli import LOG_FRAMES
    except ImportError:
        return 16_384
    return LOG_FRAMES


def _set_value(v) -> str:
    return str(v).lower() if isinstance(v, bool) else str(v)


def cmd_compare(a) -> None:
    pre = our_preset(a.algo, a.preset)
    settings = {}
    for k in KEYS:
        v = getattr(a, k)
        settings[k] = getattr(pre, k) if v is None else v
    fpu = settings["num_envs"] * settings["num_steps"]
    frames = -(-a.frames // fpu) * fpu  # both sides then run the same whole updates
    log_every = a.log_every or -(-our_log_frames() // fpu)
    out = cb.start_out(Path(a.out))
    matched = {"env": a.env, **settings, "seed": a.seed}
    summary: dict[str, Any] = {
        "algo": a.algo,
        "their_script": f"purejaxql/{THEIR_SCRIPT[a.algo]}.py",
        "frames": frames,
        "frames_requested": a.frames,
        "matched": matched,
        "preset": a.preset,
        "log_every_updates": log_every,
        **cb.host_facts(),
    }

    def write():
        (out / "summary.json").write_text(json.dumps(summary, indent=2))

    me = str(Path(__file__).resolve())
    if not a.skip_theirs:
        tdir = out / "theirs"
        tdir.mkdir()
        cmd = [str(a.their_python), me, "theirs", "--algo", a.algo, "--pjq", str(a.pjq)]
        cmd += ["--out", str(tdir), "--env", a.env, "--frames", str(frames)]
        cmd += ["--seed", str(a.seed), "--settings", json.dumps(settings)]
        cmd += ["--log", a.their_log, "--record-every", str(log_every)]
        print(f"[theirs] {summary['their_script']} ... log: {tdir / 'stdout.log'}")
        summary["theirs"] = cb.run_their_side(cmd, tdir, summary, write)
        write()
        if a.eval_episodes and summary["theirs"].get("params"):
            cmd = [str(a.their_python), me, "eval", "--algo", a.algo, "--pjq", str(a.pjq)]
            cmd += ["--params", summary["theirs"]["params"], "--env", a.env]
            cmd += ["--episodes", str(a.eval_episodes), "--seed", str(a.eval_seed)]
            cmd += ["--out", str(tdir / "eval.json")]
            summary["theirs"]["eval"] = cb.run_eval(cmd, tdir / "eval.json", tdir / "eval.log")
            write()

    if not a.skip_ours:
        env = cb.our_env(a.keep_jax_cache)
        odir = out / "ours"
        cmd = [str(cb.ROOT / ".venv" / "bin" / "scalar"), "baseline", a.algo, "--env", a.env]
        cmd += ["--frames", str(frames), "--preset", a.preset]
        cmd += ["--num-envs", str(settings["num_envs"]), "--hidden", str(settings["hidden"])]
        cmd += ["--seed", str(a.seed), "--out", str(odir), "--log-every", str(log_every)]
        for k in KEYS:
            if k not in ("num_envs", "hidden"):
                cmd += ["--set", f"{k}={_set_value(settings[k])}"]
        summary["ours"] = cb.run_our_side(cmd, odir, out / "ours.log", env)
        write()
        if summary["ours"]["rc"] == 0 and a.eval_episodes:
            cmd = cb.our_eval_cmd(odir, a.eval_episodes, a.eval_seed)
            report = odir / "eval.json"
            summary["ours"]["eval"] = cb.run_eval(cmd, report, out / "ours-eval.log", env, cb.ROOT)
            write()
    cb.finish_pair(summary, out)


def cmd_theirs(a) -> None:
    res = run_theirs(a)
    (Path(a.out) / "timing.json").write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))


def cmd_eval(a) -> None:
    import jax

    from scalar.envs.craftax import EnvConfig

    env_config = EnvConfig(a.env)
    variables = jax.tree.map(jax.numpy.asarray, cb.load_their_params(a.params))
    meta_path = Path(a.meta) if a.meta else Path(a.params).with_suffix(".json")
    meta = json.loads(meta_path.read_text())
    policy = their_policy(a.algo, variables, Path(a.pjq), meta, env_config)
    res = cb.evaluate_policy(
        env_config, policy, f"purejaxql-{a.algo}", a.episodes, a.seed, a.max_steps
    )
    d = res.to_dict()
    out = Path(a.out) if a.out else Path(a.params).parent / "eval.json"
    out.write_text(json.dumps(d, indent=2))
    brief = {k: d[k] for k in ("policy", "episodes", "return_mean", "length_mean", "truncated")}
    print(json.dumps(brief))
    top = sorted(d["achievements"].items(), key=lambda kv: -kv[1]["rate"])[:6]
    print("  " + ", ".join(f"{k} {v['rate']:.2f}" for k, v in top))
    print(f"wrote {out}")


def _bool(s: str) -> bool:
    low = s.lower()
    if low not in ("true", "false", "1", "0", "yes", "no"):
        raise argparse.ArgumentTypeError(f"expected true/false, got {s!r}")
    return low in ("true", "1", "yes")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)

    c = sub.add_parser("compare", help="theirs then ours with matched settings")
    c.add_argument("--algo", choices=ALGOS, required=True)
    cb.add_run_args(c)
    for name, typ in (
        ("num-envs", int),
        ("num-steps", int),
        ("update-epochs", int),
        ("num-minibatches", int),
        ("hidden", int),
        ("depth", int),
        ("lr", float),
        ("gamma", float),
        ("q-lambda", float),
        ("eps-start", float),
        ("eps-finish", float),
        ("eps-decay", float),
        ("max-grad-norm", float),
    ):
        c.add_argument(f"--{name}", type=typ, default=None, help="default: from --preset")
    c.add_argument("--norm", choices=list(NORM_TO_THEIRS), default=None)
    c.add_argument("--norm-input", type=_bool, default=None, help="true/false")
    c.add_argument("--anneal-lr", type=_bool, default=None, help="true/false")
    c.add_argument("--pjq", type=Path, default=DEFAULT_PJQ, help="their checkout")
    c.add_argument("--their-python", type=Path, default=DEFAULT_THEIR_PYTHON)
    c.add_argument(
        "--their-log",
        choices=["per-update", "none"],
        default="per-update",
        help="per-update records via their wandb callback (none: no callback compiled in)",
    )
    c.add_argument(
        "--log-every",
        type=int,
        default=None,
        help="updates per metric record, both sides (default: our CLI's, about 16k frames)",
    )
    cb.add_pair_args(c, eval_seed=0)
    c.set_defaults(fn=cmd_compare)

    t = sub.add_parser("theirs", help="(their venv) train one purejaxql script in-process")
    t.add_argument("--algo", choices=ALGOS, required=True)
    t.add_argument("--pjq", default=str(DEFAULT_PJQ))
    t.add_argument("--out", required=True)
    t.add_argument("--env", default="classic", choices=list(ENV_IDS))
    t.add_argument("--frames", type=int, required=True)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--settings", required=True, help="JSON of our QConfig fields (KEYS)")
    t.add_argument("--log", choices=["per-update", "none"], default="per-update")
    t.add_argument("--record-every", type=int, default=1, help="updates per record")
    t.set_defaults(fn=cmd_theirs)

    e = sub.add_parser("eval", help="(their venv) evaluate their params with our protocol")
    e.add_argument("--algo", choices=ALGOS, required=True)
    e.add_argument("--params", required=True, help="params.msgpack written by `theirs`")
    e.add_argument("--meta", default=None, help="default: params.json beside --params")
    e.add_argument("--pjq", default=str(DEFAULT_PJQ))
    cb.add_eval_args(e, eval_seed=0)
    e.set_defaults(fn=cmd_eval)

    a = p.parse_args()
    a.fn(a)


if __name__ == "__main__":
    main()
