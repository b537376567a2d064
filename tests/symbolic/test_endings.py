"""How evaluation episodes end, read from z after their last step."""

from __future__ import annotations

import numpy as np

from scalar.symbolic.endings import ends_text, episode_ends, failure_cause, ran_out_order
from scalar.symbolic.registry import UNSEEN_DISTANCE, get_registry

REGISTRY = get_registry("classic")


def z_row(**values: float) -> np.ndarray:
    """A z with every need full, no lava in view, and ``values`` (``intrinsic_food=0``)."""
    z = np.zeros(REGISTRY.size, np.float32)
    for need in ("health", "food", "drink", "energy"):
        z[REGISTRY.index(f"intrinsic:{need}")] = 9.0
    z[REGISTRY.index("closest:LAVA")] = UNSEEN_DISTANCE
    for key, v in values.items():
        kind, name = key.split("_", 1)
        z[REGISTRY.index(f"{kind}:{name.upper() if kind == 'closest' else name}")] = v
    return z


def test_each_episode_gets_one_ending_and_deaths_say_what_was_left():
    rows = [
        z_row(),  # reached the goal
        z_row(),  # still running at the step cap
        z_row(intrinsic_health=0, intrinsic_energy=0, intrinsic_food=3),
        z_row(intrinsic_health=0, intrinsic_energy=0, intrinsic_food=5),
        z_row(intrinsic_health=0, intrinsic_food=1, closest_lava=0),  # lava, needs aside
        z_row(intrinsic_health=0, intrinsic_food=7),  # damage: every need above 0
        z_row(intrinsic_health=4),  # ended with health left: the game's time limit
    ]
    z = np.stack(rows)
    ended = np.array([True, False, True, True, True, True, True])
    success = np.array([True, False, False, False, False, False, False])
    asleep = np.array([False, False, True, False, False, True, True])
    length = np.array([50, 99, 300, 500, 10, 90, 10000])
    out = episode_ends(REGISTRY, z, ended, asleep, length, success)
    assert out["ends"] == {
        "death (energy)": 2,
        "death (health)": 1,
        "death (lava)": 1,
        "running": 1,
        "success": 1,
        "timeout": 1,
    }
    assert list(out["ends"])[0] == "death (energy)"  # the commonest first
    deaths = out["deaths"]
    assert deaths["count"] == 4
    assert deaths["asleep"] == 0.5  # the timeout's sleep is not a death's
    assert deaths["length_mean"] == (300 + 500 + 10 + 90) / 4
    assert deaths["needs"] == {"food": 4.0, "drink": 9.0, "energy": 4.5}
    assert deaths["at_zero"] == {"food": 0.0, "drink": 0.0, "energy": 0.5}
    text = ends_text(out)
    assert text.startswith("episodes ended: death (energy) 2, death (health) 1")
    assert "energy 4.5" in text and "asleep 50%" in text and "225 steps" in text


def test_no_deaths_and_no_success_flags():
    z = np.stack([z_row(), z_row(intrinsic_health=2)])
    out = episode_ends(REGISTRY, z, np.array([False, True]), np.zeros(2, bool), np.ones(2))
    assert out == {"ends": {"running": 1, "timeout": 1}, "deaths": {"count": 0}}
    assert "at death" not in ends_text(out)
    assert ends_text({"achievements": {}}) is None  # an evaluation from before endings


def test_a_damaged_record_gives_what_it_can_and_never_raises():
    damaged = {
        "ends": {"death (food)": 2, "timeout": "x", "running": None},
        "deaths": {"count": 2, "needs": {"food": "?", "drink": 3}, "asleep": [1]},
    }
    assert ends_text(damaged) == "episodes ended: death (food) 2; at death (mean): drink 3.0"
    assert ends_text({"ends": {"x": "y"}}) is None
    assert ends_text({"ends": {"timeout": 1}, "deaths": "none"}) == "episodes ended: timeout 1"
    assert ends_text({"ends": [1, 2]}) is None


def test_the_need_that_ran_out_first_is_named():
    dead = {"intrinsic:health": 0.0, "intrinsic:food": 0.0, "intrinsic:drink": 0.0}
    assert failure_cause(dead, {}) == ("death", "food")  # order unknown: NEEDS order
    assert failure_cause(dead, {}, ("drink", "food")) == ("death", "drink")
    # an order naming a need that is not at 0 passes over it
    assert failure_cause(dead | {"intrinsic:drink": 2.0}, {}, ("drink", "food")) == (
        "death",
        "food",
    )
    food, drink, energy = (REGISTRY.index(f"intrinsic:{n}") for n in ("food", "drink", "energy"))
    z = np.stack([z_row() for _ in range(8)])
    z[3:, drink] = 0  # thirst first, at step 3
    z[2:4, food] = 0  # hungry at 2, fed at 4, at 0 again from 6: it ran out at 6
    z[6:, food] = 0
    z[:, energy] = 0  # tired all along
    assert ran_out_order(z, REGISTRY) == ("energy", "drink", "food")
    z[-1, energy] = 1  # restored at the end: not out
    assert ran_out_order(z, REGISTRY) == ("drink", "food")
