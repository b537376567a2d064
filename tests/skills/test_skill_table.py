"""The compiled SkillTable agrees with the plain-Python reference, and never retraces."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from scalar.skills import SkillSpec, load_bundled_kb
from scalar.skills.compile import compile_skills, skill_done, skill_reward, step_discount
from scalar.skills.reference import reference_done, reference_reward
from scalar.skills.schema import RewardSpec, reward_of, survival_text
from scalar.symbolic.registry import UNSEEN_DISTANCE, get_registry

K_MAX = 40

# One traced program for every table and every batch below: (K,) tables, (B, D) states.
_batched_done = jax.vmap(skill_done, in_axes=(None, 0, 0, 0))
_batched_reward = jax.vmap(skill_reward, in_axes=(None, 0, 0, 0, 0))


@jax.jit
def evaluate(table, ids, z_prev, z, n):
    return _batched_done(table, ids, z, n), _batched_reward(table, ids, z_prev, z, n)


def random_states(registry, rng: np.random.Generator, batch: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer-valued (z_prev, z) pairs with a realistic spread per factor kind."""
    z = np.zeros((batch, registry.size), np.float32)
    for factor in registry.factors:
        if factor.kind == "closest":
            values = rng.integers(0, 12, batch)
            values[rng.random(batch) < 0.3] = UNSEEN_DISTANCE
        elif factor.kind == "achievement" or factor.binary:
            values = rng.integers(0, 2, batch)
        else:
            values = rng.integers(0, (factor.cap or 12) + 1, batch)
        z[:, factor.index] = values
    step = rng.integers(-2, 3, z.shape) * (rng.random(z.shape) < 0.3)
    z_prev = np.clip(z - step, 0, None).astype(np.float32)
    unseen = z_prev >= UNSEEN_DISTANCE
    z_prev[unseen] = UNSEEN_DISTANCE
    return z_prev, z


def check_agreement(
    specs: list[SkillSpec], registry, seed: int, batch: int = 48, regain: bool = True
) -> None:
    rng = np.random.default_rng(seed)
    table = compile_skills(specs, registry, max_skills=K_MAX, health_regain=regain)
    z_prev, z = random_states(registry, rng, batch)
    ids = rng.integers(0, len(specs), batch).astype(np.int32)
    n = rng.integers(1, 10, batch).astype(np.int32)
    done, reward = jax.device_get(evaluate(table, ids, z_prev, z, n))
    for b in range(batch):
        spec = specs[ids[b]]
        assert bool(done[b]) == reference_done(spec, registry, z[b], int(n[b])), spec.skill_name
        expected = reference_reward(spec, registry, z_prev[b], z[b], int(n[b]), regain)
        assert reward[b] == pytest.approx(expected, abs=1e-5), spec.skill_name


@pytest.mark.parametrize("regain", [True, False], ids=["regain", "losses-only"])
@pytest.mark.parametrize("env", ["classic", "craftax"])
@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_bundled_specs_agree_with_reference(env: str, regain: bool, seed: int) -> None:
    kb = load_bundled_kb(env)
    check_agreement(list(kb.skills), get_registry(env), seed, regain=regain)


def _decimal(draw, top: int) -> str:
    return str(draw(st.integers(0, top * 4)) / 4)


@st.composite
def synthetic_specs(draw) -> list[SkillSpec]:
    """Specs with decimal targets, several conjuncts, each op, and each reward shape."""
    registry = get_registry("classic")
    counts = ["wood", "stone", "coal", "iron", "intrinsic:food", "achievement:COLLECT_WOOD"]
    distances = ["closest:TREE", "closest:CRAFTING_TABLE", "closest:WATER"]
    specs = []
    for i in range(draw(st.integers(1, 8))):
        conditions = []
        for _ in range(draw(st.integers(1, 4))):
            op = draw(st.sampled_from(["ge", "le", "eq"]))
            factor = draw(st.sampled_from(distances if op == "le" else counts))
            target = f"lambda n: {_decimal(draw, 2)}*n + {_decimal(draw, 3)}"
            conditions.append({"factor": factor, "op": op, "target": target})
        sparse = draw(st.sampled_from([*counts, *distances, "termination"]))
        reward = {
            "sparse": sparse,
            "health_penalty": draw(st.sampled_from([0.0, 0.1, 0.5])),
            "survival": draw(st.sampled_from([0.0, 0.1, 0.5])),
        }
        needs = draw(st.sampled_from([None, ["drink"], ["food", "energy"], ["energy", "drink"]]))
        if needs is not None:
            reward["survival_needs"] = needs
        drain = draw(st.sampled_from([None, 0.0, 0.05]))
        if drain is not None:
            reward["survival_drain"] = drain
        if draw(st.booleans()):
            reward["dense"] = {
                "factor": draw(st.sampled_from(distances + counts)),
                "coefficient": 0.01,
            }
        spec = {
            "skill_name": f"Synthetic {i}",
            "gain": {"wood": {"type": "inventory", "expression": "lambda n: n"}},
            "termination": conditions,
            "reward": reward,
        }
        specs.append(SkillSpec.model_validate(spec))
    assert all(c.factor in registry for s in specs for c in s.termination)
    return specs


@settings(max_examples=40, deadline=None)
@given(specs=synthetic_specs(), seed=st.integers(0, 2**31 - 1))
def test_synthetic_specs_agree_with_reference(specs: list[SkillSpec], seed: int) -> None:
    check_agreement(specs, get_registry("classic"), seed)


def _state(registry, **values: float) -> jnp.ndarray:
    z = np.zeros(registry.size, np.float32)
    for f in registry.of_kind("closest"):
        z[f.index] = UNSEEN_DISTANCE
    z[registry.index("intrinsic:health")] = 9
    for name, value in values.items():
        z[registry.index(name.replace("__", ":"))] = value
    return jnp.asarray(z)


def test_hand_built_states() -> None:
    registry = get_registry("classic")
    kb = load_bundled_kb("classic")
    names = [s.skill_name for s in kb.skills]
    table = compile_skills(kb.skills, registry)
    wood, table_id = names.index("Collect Wood"), names.index("Place Table")
    before = _state(registry, wood=4, closest__TREE=3)
    after = _state(registry, wood=5, closest__TREE=1)
    assert bool(skill_done(table, wood, after, 5)) and not bool(skill_done(table, wood, before, 5))
    assert float(skill_reward(table, wood, before, after, 5)) == pytest.approx(1.0)  # dense is off
    closer = _state(registry, wood=4, closest__TREE=2)
    assert float(skill_reward(table, wood, before, closer, 5)) == pytest.approx(0.01)
    seen = _state(registry, wood=4, closest__TREE=5)
    unseen = _state(registry, wood=4)
    assert float(skill_reward(table, wood, unseen, seen, 5)) == 0.0  # coming into view is no reward
    hurt = _state(registry, wood=4, closest__TREE=3, intrinsic__health=7)
    assert float(skill_reward(table, wood, before, hurt, 5)) == pytest.approx(-0.2)
    # a point regained pays back what losing it cost (Craftax's own health reward), so a
    # death is never cheaper than recovering; a run made before it counted losses only
    healed = _state(registry, wood=4, closest__TREE=3, intrinsic__health=8)
    assert float(skill_reward(table, wood, hurt, healed, 5)) == pytest.approx(0.1)
    old = compile_skills(kb.skills, registry, health_regain=False)
    assert float(skill_reward(old, wood, hurt, healed, 5)) == 0.0
    assert float(skill_reward(old, wood, before, hurt, 5)) == pytest.approx(-0.2)
    far = _state(registry, closest__CRAFTING_TABLE=4)
    near = _state(registry, closest__CRAFTING_TABLE=1)
    assert bool(skill_done(table, table_id, near, 1)) and not bool(
        skill_done(table, table_id, far, 1)
    )
    assert float(skill_reward(table, table_id, far, near, 1)) == pytest.approx(
        1.0
    )  # termination edge
    assert float(skill_reward(table, table_id, near, near, 1)) == 0.0


def test_survival_pays_for_the_weighed_needs_net_change() -> None:
    """reward.survival without survival_drain: + per point of a weighed need gained, - per
    point lost (all three when survival_needs is absent); health is the health penalty's,
    and a skill without survival ignores the needs."""
    registry = get_registry("classic")
    kb = load_bundled_kb("classic")
    plant = kb.skill("Eat Plant")

    def shaped(**update):
        reward = reward_of(plant).model_copy(update={"survival": 0.1, **update})
        return plant.model_copy(update={"reward": reward})

    specs = [
        plant,
        shaped(),
        shaped(survival_needs=("drink",)),
        shaped(survival_needs=("food", "energy")),
    ]
    table = compile_skills(specs, registry)
    full = dict(intrinsic__food=5, intrinsic__drink=5, intrinsic__energy=5)
    before = _state(registry, **full)
    drank = _state(registry, **{**full, "intrinsic__drink": 6})
    drained = _state(registry, **{**full, "intrinsic__food": 4, "intrinsic__energy": 4})
    slept_hurt = _state(registry, **{**full, "intrinsic__energy": 7, "intrinsic__health": 8})
    cases = (  # z, net change per spec (none, all, drink, food+energy), health lost
        (drank, (0, 1, 1, 0), 0),
        (drained, (0, -2, 0, -2), 0),
        (slept_hurt, (0, 2, 0, 2), 1),
    )
    for z, needs, health in cases:
        for row, (spec, net) in enumerate(zip(specs, needs, strict=True)):
            expected = 0.1 * net - 0.1 * health
            assert float(skill_reward(table, row, before, z, 1)) == pytest.approx(expected)
            assert reference_reward(spec, registry, before, z, 1) == pytest.approx(expected)


def test_survival_drain_sets_what_a_drained_point_costs() -> None:
    """survival_drain 0 (what failure analysis writes) pays for restoring only: a point
    drained costs nothing, so sleeping to slow the drain earns nothing; 0.05 charges
    half. Restoring pays reward.survival either way."""
    registry = get_registry("classic")
    plant = load_bundled_kb("classic").skill("Eat Plant")

    def shaped(drain):
        update = {"survival": 0.1, "survival_needs": ("food", "drink"), "survival_drain": drain}
        return plant.model_copy(update={"reward": reward_of(plant).model_copy(update=update)})

    specs = [shaped(0.0), shaped(0.05), shaped(None)]
    table = compile_skills(specs, registry)
    full = dict(intrinsic__food=5, intrinsic__drink=5, intrinsic__energy=5)
    before = _state(registry, **full)
    mixed = _state(registry, **{**full, "intrinsic__drink": 7, "intrinsic__food": 4})
    cases = (  # z, reward per spec (drain 0, 0.05, absent)
        (_state(registry, **{**full, "intrinsic__food": 3}), (0.0, -0.1, -0.2)),
        (mixed, (0.2, 0.15, 0.1)),  # 2 drink restored, 1 food drained
        (_state(registry, **{**full, "intrinsic__energy": 2}), (0.0, 0.0, 0.0)),  # not weighed
    )
    for z, rewards in cases:
        for row, (spec, expected) in enumerate(zip(specs, rewards, strict=True)):
            assert float(skill_reward(table, row, before, z, 1)) == pytest.approx(expected)
            assert reference_reward(spec, registry, before, z, 1) == pytest.approx(expected)
    assert [survival_text(reward_of(s)) for s in specs] == [
        "0.1 food+drink",
        "0.1-0.05 food+drink",
        "0.1-0.1 food+drink",
    ]


def test_survival_needs_are_validated() -> None:
    reward = reward_of(load_bundled_kb("classic").skill("Eat Plant")).model_dump()
    for bad, words in ((["drink", "drink"], "twice"), (["sleep"], "sleep"), ([], "at least 1")):
        with pytest.raises(ValidationError, match=words):
            RewardSpec.model_validate({**reward, "survival": 0.1, "survival_needs": bad})


def test_a_skill_discounts_its_steps_by_its_own_gamma_or_the_runs() -> None:
    """reward.discount raises the acting skill's gamma; skills without one, padding
    rows and ids outside the table take the run's, and a run's higher gamma stays."""
    registry = get_registry("classic")
    specs = list(load_bundled_kb("classic").skills)
    plant = next(i for i, s in enumerate(specs) if s.skill_name == "Eat Plant")
    own = reward_of(specs[plant]).model_copy(update={"discount": 0.997})
    specs[plant] = specs[plant].model_copy(update={"reward": own})
    table = compile_skills(specs, registry, max_skills=K_MAX)
    ids = jnp.array([[plant, 0], [len(specs), -1], [K_MAX + 2, plant]])
    gamma = np.asarray(step_discount(table, ids, jnp.float32(0.99)))
    np.testing.assert_allclose(gamma, [[0.997, 0.99], [0.99, 0.99], [0.99, 0.997]], rtol=1e-6)
    trxl = np.asarray(step_discount(table, ids, jnp.float32(0.999)))  # SCALAR-TRXL's
    np.testing.assert_allclose(trxl, np.full((3, 2), 0.999), rtol=1e-6)
    for bad in (0.5, 1.0, float("nan")):
        with pytest.raises(ValidationError, match="discount"):
            RewardSpec.model_validate({**own.model_dump(), "discount": bad})


def test_padding_and_bad_ids() -> None:
    registry = get_registry("classic")
    specs = list(load_bundled_kb("classic").skills)
    table = compile_skills(specs, registry, max_skills=K_MAX)
    z = _state(registry, wood=9)
    for bad in (len(specs), K_MAX - 1, K_MAX + 3, -1):
        assert not bool(skill_done(table, bad, z, 1))
        assert float(skill_reward(table, bad, z, z, 1)) == 0.0
    with pytest.raises(ValueError, match="do not fit"):
        compile_skills(specs, registry, max_skills=len(specs) - 1)


def test_swapping_tables_does_not_recompile() -> None:
    """Adding, refining and reordering skills gives new array values of the same shapes."""
    registry = get_registry("classic")
    specs = list(load_bundled_kb("classic").skills)
    refined = specs[0].model_copy(update={"termination": None, "reward": None})
    tables = [
        compile_skills(specs[:5], registry, max_skills=K_MAX),
        compile_skills(specs, registry, max_skills=K_MAX),  # added
        compile_skills(specs[::-1], registry, max_skills=K_MAX),  # reordered
        compile_skills([refined, *specs[1:]], registry, max_skills=K_MAX),  # refined
    ]
    traces = []

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(table, skill_id, z_prev, z, n):
        traces.append(1)
        return skill_done(table, skill_id, z, n), skill_reward(table, skill_id, z_prev, z, n)

    z = _state(registry, wood=3)
    for table in tables:
        for skill_id in (0, 3):
            step(table, jnp.int32(skill_id), z, z, jnp.int32(2))
    assert len(traces) == 1
    assert step._cache_size() == 1
