"""Fixtures of the SCALAR tests."""

import pytest


@pytest.fixture
def resets(monkeypatch) -> list[int]:
    """The skill ids whose experts the run replaced (a spy on FCSkillNet.reset_expert)."""
    from scalar.algos.scalar.network import FCSkillNet

    seen: list[int] = []
    real_reset = FCSkillNet.reset_expert

    def spy(self, params, key, skill_id):
        seen.append(skill_id)
        return real_reset(self, params, key, skill_id)

    monkeypatch.setattr(FCSkillNet, "reset_expert", spy)
    return seen
