"""SCALAR's registry entry: PPO values per preset; the curriculum is its host loop.

The skill library (``RUN_DIR/library``) is its checkpoint; ``scalar train`` starts a
run, and ``scalar resume`` and ``scalar eval`` reach the curriculum and the plan-level
evaluation through the registry's ``skills`` kind.
"""

from __future__ import annotations

from scalar.rl.algorithm import Algorithm
from scalar.rl.config import PPO_CPU, PPO_PAPER, PPO_SMOKE, PPOConfig

ALGORITHM = Algorithm(
    name="scalar",
    config_type=PPOConfig,
    presets={"paper": PPO_PAPER, "cpu": PPO_CPU, "smoke": PPO_SMOKE},
    checkpoint="library",
)
