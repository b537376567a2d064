"""Which skill a decrease in a recorded execution belongs to (issue 13, item 0).

An execution of one skill often holds another skill's work: a policy collecting stone
places a table on the way, one making a pickaxe places its own table first. Summing
every decrease would charge the analysed skill for that wood, and the next recording,
where the agent happens not to place a table, would take the charge back: the count
oscillates and each change restarts the skill.

So each timestep with a change is attributed. It is another skill's when

- its action is a crafting or placing action (``MAKE_X``, ``PLACE_X``) whose product
  (the item ``x`` or ``achievement:MAKE_X``) some other KB skill gains and the analysed
  skill does not, or
- it raises a factor that some other KB skill gains and the analysed skill does not
  (a table appears, a sword is crafted).

Otherwise it is the analysed skill's own. A decrease the KB cannot explain stays the
skill's own, so nothing is hidden that no skill accounts for.

The converse holds too: a skill whose gain is a crafting or placing achievement can
succeed on another skill's work. Place Plant ends when a plant is next to the agent,
so an agent that walks up to a sapling an earlier skill planted succeeds without
planting one. Such a success is found, not made (:meth:`Attribution.made_here`): it
says nothing of what planting costs, and the success analysis leaves it out.
"""

from __future__ import annotations

from scalar.analysis.trajectory import Change, Execution
from scalar.skills.schema import KnowledgeBase, SkillSpec

CRAFTING_PREFIXES = ("MAKE_", "PLACE_")


def action_products(action: str) -> tuple[str, ...]:
    """The factors a crafting or placing action gives when it succeeds (may be none)."""
    for prefix in CRAFTING_PREFIXES:
        if action.startswith(prefix):
            return (f"achievement:{action}", action[len(prefix) :].lower())
    return ()


class Attribution:
    """Attributes the changes of executions of ``spec`` against the KB's gains."""

    def __init__(self, kb: KnowledgeBase, spec: SkillSpec):
        self.skill = skill = spec.skill_name
        self.own = set(spec.gain)
        self.gainers: dict[str, str] = {}
        """factor -> the first other skill (KB order) that gains it."""
        for other in kb.skills:
            if other.skill_name == skill:
                continue
            for key in other.gain:
                if key not in self.own:
                    self.gainers.setdefault(key, other.skill_name)
        self.crafted = {
            k
            for k in self.own
            if k.startswith("achievement:") and k.split(":", 1)[1].startswith(CRAFTING_PREFIXES)
        }
        """The skill's own gains that a crafting or placing action gives."""

    def made_here(self, execution: Execution) -> bool:
        """Whether the execution did its skill's crafting or placing itself: some step's
        action gave one of the skill's own ``achievement:MAKE_*``/``PLACE_*`` gains and
        worked. Skills without such a gain (collecting, eating) always count."""
        if not self.crafted:
            return True
        for change in execution.changes:
            products = action_products(change.action)
            if self.crafted.intersection(products) and _worked(change, products):
                return True
        return False

    def owner(self, change: Change) -> str | None:
        """The other skill this change belongs to, or None for the analysed skill's own.

        An action counts only where it did something: it used up an item or gave its
        product (a PLACE_TABLE with nowhere to place, seen because food ran down on the
        same step, is nobody's work)."""
        products = action_products(change.action)
        if products and _worked(change, products):
            if any(p in self.own for p in products):
                return None
            for product in products:
                if product in self.gainers:
                    return self.gainers[product]
        for key, delta in change.deltas.items():
            if delta > 0 and key in self.gainers:
                return self.gainers[key]
        return None

    def consumed(self, execution: Execution, factors: set[str]) -> dict[str, float]:
        """Per factor, the decreases that are the analysed skill's own."""
        out: dict[str, float] = {}
        for change in execution.changes:
            if self.owner(change) is not None:
                continue
            for key, delta in change.deltas.items():
                if key in factors and delta < 0:
                    out[key] = out.get(key, 0.0) - delta
        return out

    def incidental(self, execution: Execution, factors: set[str]) -> dict[str, dict[str, float]]:
        """Per other skill, the decreases of ``factors`` that are its consumption."""
        out: dict[str, dict[str, float]] = {}
        for change in execution.changes:
            who = self.owner(change)
            if who is None:
                continue
            for key, delta in change.deltas.items():
                if key in factors and delta < 0:
                    mine = out.setdefault(who, {})
                    mine[key] = mine.get(key, 0.0) - delta
        return out


def _worked(change: Change, products: tuple[str, ...]) -> bool:
    """The step's crafting or placing action did something: it used up an item or gave
    its product (not only an intrinsic running down on the same step)."""
    return any(
        (d < 0 and not k.startswith("intrinsic:")) or (d > 0 and k in products)
        for k, d in change.deltas.items()
    )


def absorbed_part(execution: Execution, attribution: Attribution, skill: str, n: int):
    """An execution of a step that folded ``skill`` in (ephemeral substitution), cut at
    the first change that is ``skill``'s work: an execution of ``skill`` itself, from
    the step's start to its placement. None when the step never did that work.

    The action summary is not kept: only the changes say which actions were taken.
    """
    for index, change in enumerate(execution.changes):
        if attribution.owner(change) != skill:
            continue
        changes = execution.changes[: index + 1]
        z_end = dict(execution.z_start)
        for c in changes:
            for key, delta in c.deltas.items():
                z_end[key] = z_end.get(key, 0.0) + delta
        return Execution(
            skill=skill,
            n=n,
            outcome="success",
            z_start=dict(execution.z_start),
            z_end=z_end,
            changes=changes,
            action_counts={},
            length=change.t + 1,
            restored=execution.restored,
        )
    return None
