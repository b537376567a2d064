"""The algorithm registry: CLI name -> the module whose ``ALGORITHM`` describes it.

Adding an algorithm is one module here plus one line below. Modules are imported on
first use, so ``scalar --help`` stays fast and an algorithm's dependencies load only
when it runs.
"""

from __future__ import annotations

from scalar.rl.algorithm import Algorithm, RegistryEntry, UnknownAlgorithmError, load_algorithm

REGISTRY: dict[str, RegistryEntry] = {
    "ppo-fc": RegistryEntry("scalar.algos.ppo_fc", "baseline", "PPO, feed-forward towers (D.3.1)"),
    "ppo-rnd": RegistryEntry("scalar.algos.ppo_rnd", "baseline", "PPO-FC + an RND novelty bonus"),
    "ppo-rnn": RegistryEntry("scalar.algos.ppo_rnn", "baseline", "PPO with a GRU, on sequences"),
    "ppo-trxl": RegistryEntry("scalar.algos.ppo_trxl", "baseline", "PPO, gated Transformer-XL"),
    "pqn": RegistryEntry("scalar.algos.pqn", "baseline", "PQN, BatchRenorm MLP Q-network"),
    "pqn-rnn": RegistryEntry("scalar.algos.pqn_rnn", "baseline", "PQN with an LSTM, Q(lambda)"),
    "scalar": RegistryEntry("scalar.algos.scalar.entry", "skills", "SCALAR (scalar train)"),
}


def canonical(name: str) -> str:
    """``ppo_fc`` and ``PPO-FC`` both name ``ppo-fc``."""
    return str(name).strip().lower().replace("_", "-")


def entry(name: str) -> RegistryEntry:
    key = canonical(name)
    if key not in REGISTRY:
        raise UnknownAlgorithmError(
            f"unknown algorithm {name!r}; choose one of {', '.join(REGISTRY)}"
        )
    return REGISTRY[key]


def get_algorithm(name: str) -> Algorithm:
    return load_algorithm(entry(name))


def names(kind: str | None = None) -> list[str]:
    """Registered names (of ``kind``), in registry order; imports nothing."""
    return [n for n, e in REGISTRY.items() if kind is None or e.kind == kind]
