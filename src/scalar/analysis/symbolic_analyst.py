"""The symbolic analyst: trajectory analysis without an LLM (``--llm none``).

Success evidence: what each successful execution used up is the sum of every
decrease of an item during it, so an item collected mid-skill and spent counts too
(the paper's point against reading only endpoints). A decrease that another skill's
work explains (a table placed on the way) is that skill's, not this one's
(:mod:`scalar.analysis.attribution`), and a success found ready-made (a Place
Plant that walked up to a plant already planted) is no evidence of what the skill
costs. The smallest amount any other success used is what the skill needs:
consumption is set to it and a consumable requirement to at least it, in the shape
(per-n or fixed) of the old expression. Durable
requirements stay unless a success proves them unneeded (:func:`apply_rules`).

Failure evidence: the dominant cause (death on lava, from an intrinsic or by damage,
timeout, never coming near the block the skill gathers) and prerequisites drawn from
the KB's gains that answer it (a sword against damage, the next tier when most of the
dead already held one; a pickaxe to dig toward a block; nothing against lava).
Deaths from hunger, thirst or tiredness get no prerequisite, as the paper's failure
prompt (Appendix E) has it: the skills that restore a need are known by achievements
that fire once per episode, so as a prerequisite one is met by a drink taken hours
before, and run at the end of a long chain it starts where the agent already dries
out. Staying alive is learnt within the skill. What the analysis changes instead is
the skill's reward: ``reward.survival`` (SURVIVAL_SHAPING) pays each point of the need
the agents died of restored, so that drinking (say) is rewarded when it happens rather
than hundreds of steps later, when the skill's own success (a plant that ripens after
600 steps) depends on it; and ``reward.discount`` (SURVIVAL_DISCOUNT) lengthens the
skill's horizon to about half such a wait, so that a death hundreds of steps ahead
counts against what leads to it. The drain is not charged (``survival_drain`` 0): charged, it
taught Eat Plant's agents to sleep, since food drains more slowly asleep. The skill
restarts with it. Each later review that finds another need behind the deaths adds
that need. All three at once would pay for every nap: measured on Eat Plant, agents
then slept whenever a point of energy was to be had, and zombies killed them asleep.

``survival_needs="exhausted"`` reads the same recording further: besides the need that
ran out first, it shapes every need not yet paid for that was at 0 at the end of at
least EXHAUSTED_SHARE of the failures, and when the first need is paid for already it
shapes those alone. A need the deaths already show exhausted is then not left to the
next review (Eat Plant's reviews found drink, food and energy a review period apart,
each a fresh expert, so that its last expert had 10M of 20M frames); one that never
ran out (energy, while the agents died at ~200 steps) is still not paid for.
"""

from __future__ import annotations

from collections import Counter
from statistics import median

from scalar.analysis.attribution import Attribution
from scalar.analysis.revision import (
    Evidence,
    Revision,
    apply_rules,
    expression_like,
    is_durable,
    provided_gains,
    spec_diff,
)
from scalar.analysis.trajectory import Execution
from scalar.skills.expressions import CountExpr
from scalar.skills.schema import (
    NEED_NAMES,
    SURVIVAL_SHAPING,
    KnowledgeBase,
    SkillSpec,
    reward_of,
    shaped_for_survival,
    survival_text,
)
from scalar.symbolic.registry import UNSEEN_DISTANCE, FactorRegistry

GATHERED_FROM = {"wood": "TREE", "sapling": "GRASS", "drink": "WATER"}
"""Items whose block has another name; the rest share it (iron -> IRON)."""

TOOL_ORDER = ("pickaxe", "sword")

SURVIVAL_REVIEWS = ("first", "exhausted")
"""What a survival review shapes: the need that ran out first, or every need the
failures show exhausted (see the module's note)."""

EXHAUSTED_SHARE = 0.25
"""``exhausted``: the share of the failures a need must be at 0 at the end of."""


class SymbolicAnalyst:
    name = "symbolic"

    def __init__(
        self, registry: FactorRegistry, min_successes: int = 1, survival_needs: str = "first"
    ):
        if survival_needs not in SURVIVAL_REVIEWS:
            raise ValueError(
                f"survival_needs must be one of {', '.join(SURVIVAL_REVIEWS)}, "
                f"got {survival_needs!r}"
            )
        self.registry = registry
        self.min_successes = min_successes
        self.survival_needs = survival_needs

    def review(self, spec: SkillSpec, kb: KnowledgeBase, evidence: Evidence) -> Revision | None:
        if evidence.kind == "success":
            return self.success(spec, kb, evidence)
        return self.failure(spec, kb, evidence)

    # -- success -----------------------------------------------------------------------
    def success(self, spec: SkillSpec, kb: KnowledgeBase, evidence: Evidence) -> Revision | None:
        attribution = Attribution(kb, spec)
        successes = [e for e in evidence.executions if e.success]
        wins = [e for e in successes if attribution.made_here(e)]  # not found ready-made
        if len(wins) < self.min_successes:
            return None
        n = evidence.n
        consumables = {
            f.name
            for f in self.registry.of_kind("inventory")
            if not is_durable(self.registry, f.name)
        }
        watched = (consumables - set(spec.gain)) | (set(spec.consumption) & consumables)
        own = [attribution.consumed(e, watched) for e in wins]
        used = {key: min(c.get(key, 0.0) for c in own) for key in watched}
        consumption = {
            key: expression_like(spec.consumption.get(key) or spec.requirements.get(key), v, n)
            for key, v in used.items()
            if v > 0
        }
        requirements = dict(spec.requirements)
        for key in consumables & set(requirements):
            if key in consumption:
                requirements[key] = consumption[key]
        revised, notes = apply_rules(spec, requirements, consumption, evidence, kb, self.registry)
        if revised == spec:
            return None
        reasons = _count_changes(spec, revised) + notes
        observed = {k: [c.get(k, 0.0) for c in own] for k in sorted(used)}
        details = {"successes": len(wins), "consumed_per_success": observed}
        if len(wins) < len(successes):
            details["found_not_made"] = len(successes) - len(wins)
        incidental = _incidental(attribution, wins, watched)
        if incidental:
            details["attributed_to_other_skills"] = incidental
        return Revision(revised, self.name, tuple(reasons), details)

    # -- failure -----------------------------------------------------------------------
    def failure(self, spec: SkillSpec, kb: KnowledgeBase, evidence: Evidence) -> Revision | None:
        fails = [e for e in evidence.executions if not e.success]
        if not fails:
            return None
        cause, share = dominant_cause(fails, self.target_block(spec))
        header = f"dominant failure: {cause} in {share:.0%} of {len(fails)} failures"
        if cause in SURVIVAL_CAUSES:
            details = {"cause": cause, "share": share}
            needs = [SURVIVAL_CAUSES[cause]]
            if self.survival_needs == "exhausted":
                out = exhausted(fails)
                details["exhausted"] = out
                needs += also_exhausted(spec, needs[0], out, len(fails))
            return survival_revision(spec, needs, self.name, header, details)
        wanted = self.remedies(cause, spec, kb, fails)
        requirements = dict(spec.requirements)
        for key in wanted:
            requirements.setdefault(key, CountExpr.constant(1))
        revised, notes = apply_rules(
            spec, requirements, spec.consumption, evidence, kb, self.registry
        )
        details = {"cause": cause, "share": share, "failures": len(fails), "proposed": wanted}
        if revised == spec:  # unchanged, and analysis.jsonl says what was found
            held = ", ".join(repr(k) for k in wanted)
            why = f"{held} already required" if wanted else "no gain in the KB answers it"
            return Revision(spec, self.name, (header, f"nothing to add: {why}"), details)
        reasons = [header] + [f"added prerequisite {k!r}" for k in wanted] + notes
        return Revision(revised, self.name, tuple(reasons), details)

    def target_block(self, spec: SkillSpec) -> str | None:
        """The closest:<BLOCK> factor of what the skill gathers, if the env tracks it."""
        for key in spec.gain:
            block = GATHERED_FROM.get(key.split(":")[-1], key.split(":")[-1].upper())
            name = f"closest:{block}"
            if name in self.registry:
                return name
        return None

    def remedies(
        self, cause: str, spec: SkillSpec, kb: KnowledgeBase, fails: list[Execution] = ()
    ) -> list[str]:
        """Prerequisites from the KB's gains that answer ``cause`` (the weakest tier first):
        a sword against death by damage, a pickaxe when the block was never near. A
        timeout, a survival need or lava gets none (see the module's note; no tool
        protects from lava). A tool the agents already held when most of ``fails``
        began is not what they lacked: the next tier is proposed instead (a plan that
        makes a wood sword for an earlier step already hands it on)."""
        if cause in ("timeout", "death (lava)") or cause in SURVIVAL_CAUSES:
            return []
        kind = "sword" if cause.startswith("death") else "pickaxe"
        have = set(spec.requirements) | set(spec.gain)
        held = {key for key in _held_by_most(fails) if key.endswith(f"_{kind}")}
        tools = [
            key
            for key in _in_kb_order(kb)
            if key.endswith(f"_{kind}") and is_durable(self.registry, key)
        ]
        return [key for key in tools if key not in have and key not in held][:1]


SURVIVAL_CAUSES = {f"death ({need})": need for need in ("food", "drink", "energy")}
"""Failure causes that are a need running out, and the intrinsic."""

SURVIVAL_NOTE = (
    "no prerequisite for a survival need: its skills are known by once-per-episode "
    "achievements, and staying alive means repeating them within this skill"
)


def exhausted(fails: list[Execution]) -> dict[str, int]:
    """Per need, the failures that ended with it at 0 (a death from another cause too)."""
    return {
        need: sum(e.z_end.get(f"intrinsic:{need}", 1.0) <= 0 for e in fails) for need in NEED_NAMES
    }


def also_exhausted(spec: SkillSpec, first: str, out: dict[str, int], failures: int) -> list[str]:
    """The needs besides ``first`` that ``spec`` does not pay for yet and that were at 0
    at the end of at least EXHAUSTED_SHARE of ``failures``, the most often first."""
    paid = _paid(spec)
    found = [
        need
        for need in NEED_NAMES
        if need != first and need not in paid and out[need] >= EXHAUSTED_SHARE * failures
    ]
    return sorted(found, key=lambda need: -out[need])


def _paid(spec: SkillSpec) -> set[str]:
    """The needs ``spec``'s reward pays for restoring."""
    reward = reward_of(spec)
    return set(reward.weighed_needs()) if reward.survival >= SURVIVAL_SHAPING else set()


def survival_revision(
    spec: SkillSpec, needs: str | list[str], analyst: str, header: str, details: dict
) -> Revision:
    """The answer to deaths from ``needs`` (the first the one they died of): the skill's
    reward pays for each (SURVIVAL_SHAPING, added to the ones it weighs), or, when it
    already does, an unchanged spec with the reasons."""
    needs = [needs] if isinstance(needs, str) else list(needs)
    revised = spec
    for need in needs:
        revised = shaped_for_survival(revised, need)
    paid = _paid(spec)
    need = "+".join([n for n in needs if n not in paid] or needs)
    before, after = survival_text(reward_of(spec)), survival_text(reward_of(revised))
    if revised == spec:
        note = f"reward.survival already pays for {need} ({before}): the skill trains on"
        return Revision(spec, analyst, (header, SURVIVAL_NOTE, note), details)
    changes = []
    if len(needs) > 1:
        counts = details.get("exhausted", {})
        shown = ", ".join(f"{n} {counts[n]}" for n in needs[1:] if n in counts)
        changes.append(f"also at 0 at the end of the failures: {shown}")
    if before != after:
        change = f"reward.survival {before} -> {after}: each point of {need} restored pays"
        if reward_of(revised).drain():  # a skill shaped before survival_drain existed
            change += ", each point drained costs"
        changes.append(change)
    old_discount, new_discount = reward_of(spec).discount, reward_of(revised).discount
    if old_discount != new_discount:
        changes.append(
            f"reward.discount {discount_text(old_discount)} -> {new_discount:g}: "
            "staying alive pays at the end of the wait"
        )
    return Revision(revised, analyst, (header, SURVIVAL_NOTE, *changes), details)


def discount_text(discount: float | None) -> str:
    """A spec's discount as analysis.jsonl writes it: ``run's`` when it has none."""
    return "run's" if discount is None else f"{discount:g}"


def _held_by_most(fails) -> set[str]:
    """Factors at >= 1 at the start of at least half of ``fails``."""
    counts: Counter = Counter()
    for e in fails:
        counts.update(k for k, v in e.z_start.items() if v >= 1)
    return {k for k, c in counts.items() if 2 * c >= len(fails)} if fails else set()


def death_need(fails: list[Execution], block: str | None) -> str | None:
    """The need whose running out dominates ``fails``, if one does."""
    return SURVIVAL_CAUSES.get(dominant_cause(fails, block)[0]) if fails else None


def restorers(kb: KnowledgeBase, need: str, exclude: str | None = None) -> list[tuple[str, str]]:
    """(skill, its achievement key) of every KB skill that restores ``intrinsic:<need>``
    and needs nothing first, in KB order: what the failure summary names for a death
    from that need (Eat Cow, not Eat Plant, which would make it a chain of its own)."""
    out = []
    for skill in kb.skills:
        if skill.skill_name == exclude or f"intrinsic:{need}" not in skill.gain:
            continue
        if skill.requirements:
            continue
        marks = [k for k in skill.gain if k.startswith("achievement:")]
        if marks:
            out.append((skill.skill_name, marks[0]))
    return out


def failure_summary(fails: list[Execution], block: str | None, kb: KnowledgeBase, skill: str):
    """One paragraph of failure evidence, the same for the LLM as for the symbolic
    analyst: the dominant cause and share, and the skills that restore a need."""
    if not fails:
        return "No failed execution was recorded: the skill was never reached in time."
    cause, share = dominant_cause(fails, block)
    text = f"Dominant failure: {cause} in {share:.0%} of {len(fails)} failed executions."
    need = SURVIVAL_CAUSES.get(cause)
    if cause == "death (lava)":
        text += " Lava ends an episode at once and no item protects from it."
    if need is not None:
        found = restorers(kb, need, skill)
        names = ", ".join(f"{name} ({key})" for name, key in found) or "none in the KB"
        text += (
            f" Skills that restore {need}: {names}; their achievements fire once per"
            " episode, so the skill must learn to repeat them while it runs."
        )
    return text


def dominant_cause(fails: list[Execution], block: str | None) -> tuple[str, float]:
    """The most common failure cause and its share of the failures, in two questions:
    did most of them die, and then of what. Asked at once, deaths split over their
    causes lose to the executions still running when the recording stopped: Eat Plant's
    agents, dying of hunger, thirst, tiredness and zombies at ~300 steps of the plant's
    600, would read as a timeout (say 4 of 10) and get no answer."""
    deaths = Counter(f"death ({e.death_cause})" for e in fails if e.outcome == "death")
    others: Counter = Counter()
    for e in fails:
        if e.outcome == "death":
            continue
        if block and e.nearest.get(block, UNSEEN_DISTANCE) >= UNSEEN_DISTANCE:
            others[f"never near {block.split(':')[1]}"] += 1
        else:
            others["timeout"] += 1
    pool = deaths if deaths.total() >= others.total() else others  # a death is an outcome
    cause, count = pool.most_common(1)[0]
    return cause, count / len(fails)


def _incidental(attribution: Attribution, wins, watched) -> dict[str, dict[str, float]]:
    """Per other skill, the largest amount of each item it took in any one success."""
    out: dict[str, dict[str, float]] = {}
    for e in wins:
        for who, amounts in attribution.incidental(e, watched).items():
            mine = out.setdefault(who, {})
            for key, v in amounts.items():
                mine[key] = max(mine.get(key, 0.0), v)
    return out


def _in_kb_order(kb: KnowledgeBase) -> list[str]:
    seen: list[str] = []
    gains = provided_gains(kb)
    for skill in kb.skills:
        seen += [k for k in skill.gain if k in gains and k not in seen]
    return seen


def _count_changes(old: SkillSpec, new: SkillSpec) -> list[str]:
    return [
        f"{field} {key}: {before or '-'} -> {after or '-'}"
        for field, changes in spec_diff(old, new).items()
        for key, (before, after) in changes.items()
    ]


def summary(executions: list[Execution]) -> dict:
    """Median length and outcome counts, for logs."""
    return {
        "executions": len(executions),
        "outcomes": dict(Counter(e.outcome for e in executions)),
        "median_length": median(e.length for e in executions) if executions else None,
    }
