"""What ``scalar train`` resolves its flags into: a SCALAR run's configuration, as
config.json stores it, and the KB it starts from. Reports, tables and the CLI read
runs with it without the training loop (``curriculum.py``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from scalar.algos.ppo_trxl import TRXLConfig
from scalar.algos.scalar.learner import ScalarConfig
from scalar.algos.scalar.review import AnalysisConfig
from scalar.algos.scalar.run_analyst import LLMSettings
from scalar.envs.craftax import EnvConfig
from scalar.rl.config import PPOConfig, derive
from scalar.skills import KnowledgeBase, load_bundled_kb, load_kb


@dataclass(frozen=True)
class TrainRunConfig:
    """What ``scalar train`` resolves its flags into (stored in config.json)."""

    env: EnvConfig
    ppo: PPOConfig
    scalar: ScalarConfig
    goal: str
    kb_path: str | None = None
    """None: the bundled (hand-written) KB of the env."""
    frames_per_skill: int = 100_000_000
    total_frames: int | None = None
    """The run's whole budget (paper: 1e9): each prerequisite takes up to
    ``frames_per_skill`` of it and the goal skill what remains. None: no total."""
    reset_prob: float = 0.9
    graduate_at: float = 0.3
    goal_success: float = 0.99
    """Goal skills train to this success rate (or until their budget is spent); they
    graduate, as every skill does, at ``graduate_at``."""
    min_attempts: int = 32
    """Episodes on the target needed before a success rate counts."""
    max_restarts: int = 3
    """Refinements (restarts) allowed per skill before its spec is kept as is."""
    max_reshapes: int = 3
    """Revisions of a skill's reward alone (survival shaping) allowed per skill. They do
    not count against ``max_restarts`` (one per need, so three cover Classic's): spent
    restarts kept a need out of Eat Plant's reward in runs/eat-plant-rs."""
    reshape_keeps_expert: bool = False
    """A reward-only revision trains on with the skill's expert (True) or a fresh one
    (False: as any revision does, the paper's "a changed skill restarts"). Measured on
    Eat Plant with food shaping alone (2026-12-21, seed 0), neither taught eating within
    2.6-3M frames: eat_cow 0-1% of fresh episodes with the kept expert (runs/
    eat-plant-m12b) and with a fresh one (runs/eat-plant-m12c); those agents died of
    thirst first. With the cause fixed (2026-12-24, seed 0, docs/runs), a kept expert
    took up drink and food shaping but, shaped for energy, never learnt to sleep in
    8M frames (Wake Up 0-2%), where a fresh one did (66-88%)."""
    max_retrains: int = 1
    """Algorithm 1: a prerequisite that spends its budget below ``graduate_at``, and
    whose analysis changes nothing, trains this many more
    budgets (from where it stands) before the curriculum builds on it ungraduated."""
    seed: int = 0
    analysis: AnalysisConfig = field(default_factory=AnalysisConfig)
    llm: LLMSettings = field(default_factory=LLMSettings)
    eval_every: int = 0
    """Frames (over all skills) between evaluations of the goal plan on fresh worlds
    with no restores (RUN_DIR/evals.jsonl, the curves); 0: none."""
    eval_episodes: int = 256
    checkpoint_every: int = 50
    """Updates between mid-skill checkpoints (RUN_DIR/progress, ``progress.py``), so a
    resume loses at most that much of a long skill; 0: the library at skill boundaries
    only."""
    ephemeral_substitution: bool = True
    """Appendix D.2: a skill that needs an ephemeral gain (a table next to the agent)
    takes the placing skill's requirements and consumption instead, and places it
    itself; plans, Frontier Checkpointing and analysis follow. False: placements are
    steps of their own (the ablation, and runs made before this existed)."""

    health_regain: bool = True
    """A point of health regained pays what losing it cost (Craftax's own reward, and the
    authors' ``health_penalty``). False: losses only, so that surviving with recurring
    damage earns less than dying at once (runs made before this existed)."""

    def to_dict(self) -> dict:
        d = asdict(self)
        d["env"] = self.env.to_dict()
        d["algo"] = "scalar"
        d["derived"] = asdict(derive(self.ppo, self.frames_per_skill))
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainRunConfig:
        """Rebuild from config.json; ValueError names what is missing or wrong."""
        try:
            return cls._from_dict(d)
        except KeyError as err:
            raise ValueError(f"config.json: missing field {err}") from None
        except (TypeError, AttributeError) as err:
            raise ValueError(f"config.json: {err}") from None

    @classmethod
    def _from_dict(cls, d: dict) -> TrainRunConfig:
        scalar = ScalarConfig(**d["scalar"])
        ppo_type = TRXLConfig if scalar.backbone == "trxl" else PPOConfig
        return cls(
            env=EnvConfig.from_dict(d["env"]),
            ppo=ppo_type(**d["ppo"]),
            scalar=scalar,
            analysis=AnalysisConfig(**d.get("analysis", {})),
            llm=LLMSettings(**d.get("llm", {})),
            **{
                k: d[k]
                for k in (
                    "goal",
                    "kb_path",
                    "frames_per_skill",
                    "total_frames",
                    "reset_prob",
                    "graduate_at",
                    "goal_success",
                    "min_attempts",
                    "max_restarts",
                    "max_reshapes",
                    "max_retrains",
                    "seed",
                    "eval_every",
                    "eval_episodes",
                    "checkpoint_every",
                )
                if k in d
            },
            # a config written before substitution existed trained without it
            ephemeral_substitution=_flag(d, "ephemeral_substitution"),
            # and one written before health_regain existed trained on losses only
            health_regain=_flag(d, "health_regain"),
            # one written with max_reshapes and before this switch kept the expert
            reshape_keeps_expert=_flag(d, "reshape_keeps_expert", "max_reshapes" in d),
        )


def _flag(d: dict, name: str, absent: bool = False) -> bool:
    """A switch of config.json; ``absent`` (off unless given) for a config from before
    it existed."""
    value = d.get(name, absent)
    if not isinstance(value, bool):
        raise TypeError(f"{name} must be true or false, got {value!r}")
    return value


def load_run_kb(cfg: TrainRunConfig) -> KnowledgeBase:
    return load_kb(cfg.kb_path) if cfg.kb_path else load_bundled_kb(cfg.env.name)
