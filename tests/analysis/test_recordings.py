"""Cutting recorded arrays into executions."""

from __future__ import annotations

import numpy as np

from scalar.analysis.recordings import action_names, extract
from scalar.symbolic.registry import UNSEEN_DISTANCE, get_registry

REGISTRY = get_registry("classic")
WOOD, HEALTH = REGISTRY.index("wood"), REGISTRY.index("intrinsic:health")


def trace(horizon=8, envs=2):
    d = REGISTRY.size
    z = np.zeros((horizon, envs, d), np.float32)
    for name in ("health", "food", "drink", "energy"):
        z[..., REGISTRY.index(f"intrinsic:{name}")] = 9
    for f in REGISTRY.factors:  # nothing in sight, as a recording reports it
        if f.kind == "closest":
            z[..., f.index] = UNSEEN_DISTANCE
    return {
        "z": z,
        "z_next": z.copy(),
        "action": np.zeros((horizon, envs), np.int32),
        "pointer": np.zeros((horizon, envs), np.int32),
        "restored": np.zeros((horizon, envs), bool),
        "finished": np.zeros((horizon, envs), bool),
        "done": np.zeros((horizon, envs), bool),
    }


def test_success_then_death_then_unfinished():
    t = trace()
    # env 0: step 0 collects a wood at t=1 and finishes at t=2; step 1 dies at t=5
    t["z_next"][1:, 0, WOOD] = 1
    t["z"][2:, 0, WOOD] = 1
    t["action"][1, 0] = 5
    t["finished"][2, 0] = True
    t["pointer"][3:6, 0] = 1
    t["z_next"][5, 0, HEALTH] = 0
    t["done"][5, 0] = True
    # env 1 never finishes step 0
    steps = [("Collect Wood", 1), ("Place Table", 1)]
    out = extract(t, REGISTRY, steps, unfinished_after=4)
    first, second = out[0], out[1]
    wood = next(e for e in first if e.success)
    assert wood.length == 3 and wood.changes[0].t == 1
    assert wood.changes[0].deltas == {"wood": 1.0}
    assert wood.changes[0].action == action_names("classic")[5]
    assert wood.z_start["wood"] == 0 and wood.z_end["wood"] == 1
    death = second[0]
    assert death.outcome == "death" and death.death_cause == "health" and death.length == 3
    # env 0 starts a new episode at t=6 (2 steps: too short); env 1 ran all 8 steps
    unfinished = [e for e in first if e.outcome == "unfinished"]
    assert len(unfinished) == 1 and unfinished[0].length == 8


def test_a_death_names_the_need_that_ran_out_first():
    """Food and drink both at 0 when the agent dies: thirst came first, so it is named
    (in NEEDS order it would read food, and hide the thirst)."""
    t = trace()
    food, drink = REGISTRY.index("intrinsic:food"), REGISTRY.index("intrinsic:drink")
    t["z_next"][2:, 0, drink] = 0
    t["z"][3:, 0, drink] = 0
    t["z_next"][4:, 0, food] = 0
    t["z"][5:, 0, food] = 0
    t["z_next"][5, 0, HEALTH] = 0
    t["done"][5, 0] = True
    death = extract(t, REGISTRY, [("Eat Plant", 1)])[0][0]
    assert death.outcome == "death" and death.death_cause == "drink"
    t["z_next"][:, 0, food] = 0  # hungry from the start: food ran out first
    t["z"][:, 0, food] = 0
    assert extract(t, REGISTRY, [("Eat Plant", 1)])[0][0].death_cause == "food"


def test_limit_keeps_the_first_successes():
    t = trace(horizon=6, envs=3)
    t["finished"][0, :] = True
    out = extract(t, REGISTRY, [("Collect Wood", 1)], limit=2)
    assert [e.success for e in out[0]] == [True, True]


def test_a_death_on_lava_is_lava_whatever_the_needs():
    from scalar.symbolic.endings import failure_cause

    dead = {"intrinsic:health": 0.0, "intrinsic:food": 5.0, "intrinsic:drink": 5.0}
    on_lava = {"closest:LAVA": 0.0}
    assert failure_cause(dead, on_lava) == ("death", "lava")
    assert failure_cause(dead | {"intrinsic:drink": 0.0}, on_lava) == ("death", "lava")
    assert failure_cause(dead | {"intrinsic:drink": 0.0}, {"closest:LAVA": 1.0}) == (
        "death",
        "drink",
    )
    assert failure_cause(dead, {}) == ("death", "health")
    assert failure_cause(dead | {"intrinsic:health": 3.0}, on_lava) == ("timeout", None)


def test_agents_still_waiting_at_the_end_are_failures_only_past_the_threshold():
    """A ~250-step chain: three envs die at step 311 and run 200 steps more to the
    recording's end; one dies at step 450. At the old threshold (half a 256-step round)
    the three still running are failures and nearly match the deaths; at the chain's
    episode length (what TrajectoryAnalysis.unfinished_after gives) they have not
    failed yet, and the evidence is the four deaths."""
    from collections import Counter

    t = trace(horizon=512, envs=4)
    for t_end, envs in ((311, slice(1, 4)), (450, 0)):
        t["z_next"][t_end, envs, HEALTH] = 0
        t["done"][t_end, envs] = True
    steps = [("Eat Plant", 1)]
    for after, outcomes in ((251, {"death": 4}), (128, {"death": 4, "unfinished": 3})):
        out = extract(t, REGISTRY, steps, unfinished_after=after)[0]
        assert Counter(e.outcome for e in out) == outcomes


def test_first_per_env_samples_how_executions_end_not_the_quickest():
    """Two envs die of damage every 20 steps (restored, they die again); six die of
    tiredness at step 300. The first ten failures to end (``limit``) are all the quick
    deaths, nine of them from those two envs; each env's first execution gives the six
    tiredness deaths against two, uncapped by the limit."""
    from collections import Counter

    energy = REGISTRY.index("intrinsic:energy")
    t = trace(horizon=320, envs=8)
    for env in (0, 1):
        for t_end in range(19, 320, 20):
            t["z_next"][t_end, env, HEALTH] = 0
            t["done"][t_end, env] = True
    t["z_next"][300, 2:, HEALTH] = 0
    t["z_next"][300, 2:, energy] = 0
    t["done"][300, 2:] = True
    steps = [("Eat Plant", 1)]
    first_k = extract(t, REGISTRY, steps, limit=10)[0]
    assert Counter(e.death_cause for e in first_k) == {"health": 10}
    sample = extract(t, REGISTRY, steps, limit=10, first_per_env=True)[0]
    assert Counter(e.death_cause for e in sample) == {"energy": 6, "health": 2}
    # a failure after an env's first execution is not kept, nor an unfinished one
    t["done"][300, 2:] = False
    later = extract(t, REGISTRY, steps, unfinished_after=10, first_per_env=True)[0]
    assert Counter(e.outcome for e in later) == {"death": 2, "unfinished": 6}
