import pytest

from scalar.symbolic.registry import UnknownFactorError, get_registry


def test_classic_layout():
    reg = get_registry("classic")
    assert reg.index("wood") == 0
    assert reg["stone_pickaxe"].binary and reg["wood"].cap == 9
    assert reg.index("achievement:COLLECT_WOOD") == 12
    assert "closest:CRAFTING_TABLE" in reg
    assert len(set(reg.names)) == reg.size == 12 + 22 + 4 + 17


def test_craftax_reads_the_real_achievement_enum():
    from craftax.craftax.constants import Achievement

    reg = get_registry("craftax")
    assert len(reg.achievements) == len(Achievement)
    for name, idx in zip(reg.achievements, reg.achievement_ids):
        assert Achievement[name].value == idx
    for name in (
        "level:player_level",
        "level:monsters_killed_1",
        "intrinsic:mana",
        "closest:LADDER_DOWN",
        "pickaxe",
        "bow",
    ):
        assert name in reg


def test_misspelt_name_is_an_error_with_a_suggestion():
    with pytest.raises(UnknownFactorError, match="did you mean 'wood'"):
        get_registry("classic").index("wod")


def test_unknown_env():
    with pytest.raises(ValueError, match="unknown env"):
        get_registry("minecraft")
