"""The proposal pipeline (Phases 1-3, checks, validation) with scripted model answers.

The scripted model reads each prompt to see which phase and skill it is asked about,
then answers from a table; tests replace single answers to inject bad output. Real
Craftax-Classic states (for the checks) are built once per module.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from scalar.llm.base import Request
from scalar.llm.checks import ProbeStates, probe_states
from scalar.llm.client import LLMClient
from scalar.llm.fake import ScriptedProvider
from scalar.llm.proposer import ProposalError, propose_kb
from scalar.planner.operators import initial_state
from scalar.skills.kb import kb_to_json, parse_kb
from scalar.symbolic.registry import UNSEEN_DISTANCE, get_registry

TUTORIAL = "Chop trees for wood. Place a table. Craft pickaxes at the table. Mine stone."

ONE = "lambda n: 1"


def gain(key: str, kind: str = "inventory", expr: str = "lambda n: n") -> dict:
    return {key: {"type": kind, "expression": expr}}


SKILLS = {
    "Collect Wood": {
        "gain": {**gain("wood"), **gain("achievement:COLLECT_WOOD", "achievement", ONE)},
        "p2": {"requirements": {}, "consumption": {}, "ephemeral": False},
        "p3": {
            "termination": [{"factor": "wood", "op": "ge", "target": "lambda n: n"}],
            "reward": {"sparse": "wood", "dense": {"factor": "closest:TREE", "coefficient": 0.01}},
        },
    },
    "Place Table": {
        "gain": gain("achievement:PLACE_TABLE", "achievement", ONE),
        "p2": {
            "requirements": {"wood": "lambda n: 2"},
            "consumption": {"wood": "lambda n: 2"},
            "ephemeral": True,
        },
        "p3": {
            "termination": [{"factor": "closest:CRAFTING_TABLE", "op": "le", "target": ONE}],
            "reward": {"sparse": "termination"},
        },
    },
    "Make Wood Pickaxe": {
        "gain": gain("wood_pickaxe", expr=ONE),
        "p2": {
            "requirements": {"wood": ONE, "achievement:PLACE_TABLE": ONE},
            "consumption": {"wood": ONE},
            "ephemeral": False,
        },
        "p3": {
            "termination": [{"factor": "wood_pickaxe", "op": "ge", "target": ONE}],
            "reward": {"sparse": "wood_pickaxe", "health_penalty": 0.05},
        },
    },
    "Collect Stone": {
        "gain": gain("stone"),
        "p2": {"requirements": {"wood_pickaxe": ONE}, "consumption": {}, "ephemeral": False},
        "p3": {
            "termination": [{"factor": "stone", "op": "ge", "target": "lambda n: n"}],
            "reward": {
                "sparse": "stone",
                "dense": {"factor": "closest:STONE", "coefficient": 0.005},
            },
        },
    },
    "Make Stone Pickaxe": {
        "gain": gain("stone_pickaxe", expr=ONE),
        "p2": {
            "requirements": {
                "wood": ONE,
                "stone": ONE,
                "wood_pickaxe": ONE,
                "achievement:PLACE_TABLE": ONE,
            },
            "consumption": {"wood": ONE, "stone": ONE},
            "ephemeral": False,
        },
        "p3": {
            "termination": [{"factor": "stone_pickaxe", "op": "ge", "target": ONE}],
            "reward": {"sparse": "stone_pickaxe"},
        },
    },
}


def phase_of(request: Request) -> str:
    first = request.messages[0].content
    for title, phase in (
        ("# Turn a game guide", "p1"),
        ("# Where a skill happens", "floors"),
        ("# What one skill needs", "p2"),
        ("# When one skill is done", "p3"),
    ):
        if first.startswith(title):
            return phase
    raise AssertionError(f"unknown prompt: {first[:60]!r}")


def skill_of(request: Request) -> str:
    """The skill a Phase 2/3 prompt is about (the JSON after its 'skill' heading)."""
    text = request.messages[0].content
    section = re.split(r"## The skill(?: to analyse)?\n", text, maxsplit=1)[1]
    return re.search(r'"skill_name": "([^"]+)"', section).group(1)


class World:
    """Answers every prompt from ``skills``; ``override[(phase, skill)]`` is a list of
    replies used in order (one per attempt), for injecting bad output."""

    def __init__(self, skills: dict, extra_p1: dict | None = None) -> None:
        self.skills = {**skills, **(extra_p1 or {})}
        self.override: dict[tuple[str, str], list[str]] = {}
        self.seen: list[tuple[str, str, int]] = []

    def __call__(self, request: Request) -> str:
        phase = phase_of(request)
        skill = "" if phase == "p1" else skill_of(request)
        attempt = (len(request.messages) - 1) // 2
        self.seen.append((phase, skill, attempt))
        replies = self.override.get((phase, skill))
        if replies:
            return replies[min(attempt, len(replies) - 1)]
        if phase == "p1":
            skills = [
                {"skill_name": n, "description": f"{n}.", "gain": s["gain"], **s.get("p1", {})}
                for n, s in self.skills.items()
            ]
            return "Here is the KB:\n```json\n" + json.dumps({"skills": skills}) + "\n```"
        if phase == "floors":
            return f"FLOOR NOTE for {skill}: floor 0, stone tools suffice."
        return json.dumps({"skill_name": skill, **self.skills[skill][phase]})


def client_for(world: World) -> tuple[LLMClient, ScriptedProvider]:
    provider = ScriptedProvider([world] * 500)
    return LLMClient(provider, sleep=lambda _: None), provider


@pytest.fixture(scope="session")
def classic_probe() -> ProbeStates:
    """Real Craftax-Classic resets and random steps (compiled once per session)."""
    return probe_states("classic", num_envs=4, num_steps=8)


def run(world: World, probe: ProbeStates, env: str = "classic", **options):
    client, _ = client_for(world)
    return propose_kb(client, env, TUTORIAL, probe=probe, **options)


def discarded(result) -> dict[str, tuple[str, str]]:
    return {d.skill: (d.phase, d.reason) for d in result.report.discarded}


def test_pipeline_builds_a_valid_classic_kb(classic_probe) -> None:
    world = World(SKILLS)
    lines: list[str] = []
    result = run(world, classic_probe, progress=lines.append)
    kb = result.kb
    assert [s.skill_name for s in kb.skills] == list(SKILLS)
    assert parse_kb(json.loads(kb_to_json(kb))) == kb
    table = kb.skill("Place Table")
    assert table.ephemeral and table.consumption["wood"].b == 2
    assert kb.skill("Collect Stone").reward.dense.coefficient == 0.005
    assert "scripted:scripted-model" in kb.provenance and "phase3_reward.v1" in kb.provenance
    report = result.report.to_dict()
    assert report["templates"]["phase1_extract"] == "phase1_extract.v1"
    assert set(report["usage"]["phases"]) == {
        "phase1_extract",
        "phase2_requirements",
        "phase3_reward",
    }
    assert report["usage"]["phases"]["phase2_requirements"]["calls"] == len(SKILLS)
    assert not report["discarded"] and not report["goals"]
    assert any(line.startswith("phase 3 [5/5]") for line in lines)
    p2 = [s for s in world.seen if s[0] == "p2"]
    assert len(p2) == len(SKILLS)  # one Phase 2 call per skill


def test_offline_replay_from_the_cache_gives_the_same_kb(classic_probe, tmp_path) -> None:
    from scalar.llm.cache import ResponseCache

    world = World(SKILLS)
    world.override[("p2", "Collect Stone")] = [
        "{broken",
        json.dumps({"skill_name": "Collect Stone", **SKILLS["Collect Stone"]["p2"]}),
    ]
    cache = ResponseCache(tmp_path / "cache.sqlite")
    online = LLMClient(ScriptedProvider([world] * 100), cache=cache)
    first = propose_kb(online, "classic", TUTORIAL, probe=classic_probe)
    offline = LLMClient(ScriptedProvider(), cache=cache, offline=True)
    second = propose_kb(offline, "classic", TUTORIAL, probe=classic_probe)
    assert second.kb.skills == first.kb.skills and offline.network_calls == 0
    assert second.report.usage["phases"]["phase2_requirements"]["cached"] == len(SKILLS) + 1


def test_malformed_json_and_wrong_keys_are_repaired_or_discarded(classic_probe) -> None:
    world = World(SKILLS)
    good = json.dumps({"skill_name": "Collect Stone", **SKILLS["Collect Stone"]["p2"]})
    world.override[("p2", "Collect Stone")] = [
        "{not json at all",
        json.dumps({"skill_name": "Collect Stone", "requirements": {"wod_pickaxe": ONE}}),
        good,
    ]
    world.override[("p2", "Make Stone Pickaxe")] = [
        json.dumps({"skill_name": "Make Stone Pickaxe", "requirements": {"stone_pick": ONE}})
    ]
    result = run(world, classic_probe)
    names = [s.skill_name for s in result.kb.skills]
    assert "Collect Stone" in names and "Make Stone Pickaxe" not in names
    phase, reason = discarded(result)["Make Stone Pickaxe"]
    assert phase == "phase2_requirements" and "stone_pick" in reason
    attempts = result.report.discarded[0].attempts
    assert len(attempts) == 3  # the first answer and two repairs


CODE_ANSWERS = [
    json.dumps(
        {"termination": "__import__('os').system('touch MARKER')", "reward": {"sparse": "wood"}}
    ),
    json.dumps(
        {
            "termination": [
                {
                    "factor": "wood",
                    "op": "ge",
                    "target": "lambda z: z.inv.wood >= 1 or __import__('os').system('touch MARKER')",
                }
            ],
            "reward": {"sparse": "wood"},
        }
    ),
    "def done(z):\n    import os; os.system('touch MARKER')\n    return z.inv.wood >= 1",
]


def test_code_from_the_model_is_refused_and_never_run(classic_probe, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    world = World(SKILLS)
    world.override[("p3", "Collect Stone")] = CODE_ANSWERS
    good = json.dumps(SKILLS["Make Wood Pickaxe"]["p3"])
    world.override[("p3", "Make Wood Pickaxe")] = [CODE_ANSWERS[1], good]
    result = run(world, classic_probe)
    assert not (tmp_path / "MARKER").exists()
    names = [s.skill_name for s in result.kb.skills]
    assert "Make Wood Pickaxe" in names  # repaired after one code answer
    phase, reason = discarded(result)["Collect Stone"]
    assert phase == "phase3_reward"
    attempts = " ".join(result.report.discarded[0].attempts)
    assert "looks like code" in attempts
    # a skill that needs the discarded one's gain then fails validation, with a reason
    phase, reason = discarded(result)["Make Stone Pickaxe"]
    assert phase == "validation" and reason.startswith("infeasible") and "stone" in reason


def test_skill_done_at_reset_is_discarded_after_repairs(classic_probe) -> None:
    world = World(SKILLS)
    done_at_reset = {
        "termination": [{"factor": "intrinsic:health", "op": "ge", "target": ONE}],
        "reward": {"sparse": "termination"},
    }
    world.override[("p3", "Collect Wood")] = [json.dumps(done_at_reset)]
    with pytest.raises(ProposalError, match="no proposed skill survived") as caught:
        run(world, classic_probe, max_repairs=1)
    report = caught.value.report
    first = report.discarded[0]
    assert first.skill == "Collect Wood" and first.phase == "phase3_reward"
    assert "already holds in 4 of 4 fresh worlds" in first.reason
    assert len(first.attempts) == 2
    assert all(d.phase == "validation" for d in report.discarded[1:])  # nothing gives wood


def test_infeasible_and_not_novel_skills_are_discarded_by_validation(classic_probe) -> None:
    extra = {
        "Gather Wood Again": {**SKILLS["Collect Wood"]},
        "Collect Iron": {
            "gain": gain("iron"),
            "p2": {"requirements": {"iron_pickaxe": ONE}, "consumption": {}, "ephemeral": False},
        },
        "Make Iron Pickaxe": {
            "gain": gain("iron_pickaxe", expr=ONE),
            "p2": {"requirements": {"iron": ONE}, "consumption": {"iron": ONE}, "ephemeral": False},
        },
    }
    world = World(SKILLS, extra)
    result = run(world, classic_probe)
    reasons = discarded(result)
    assert reasons["Gather Wood Again"][0] == "validation"
    assert reasons["Gather Wood Again"][1].startswith("not novel")
    assert reasons["Collect Iron"][1].startswith("infeasible")
    assert reasons["Make Iron Pickaxe"][1].startswith("infeasible")
    assert not [s for s in world.seen if s[0] == "p3" and s[1] in extra]  # no Phase 3 calls
    assert len(result.kb.skills) == len(SKILLS)


def test_phase1_invalid_output_is_a_clear_error(classic_probe) -> None:
    world = World(SKILLS)
    world.override[("p1", "")] = [
        json.dumps({"skills": [{"skill_name": "X", "gain": gain("wod")}]})
    ]
    with pytest.raises(ProposalError, match="phase 1.*unknown factor 'wod'"):
        run(world, classic_probe)


def craftax_probe() -> ProbeStates:
    """Synthetic Craftax states (the reset state of the planner), so no Craftax compile."""
    registry = get_registry("craftax")
    z = np.zeros(registry.size, np.float32)
    for name, value in initial_state(registry).items():
        z[registry.index(name)] = value
    for factor in registry.of_kind("closest"):
        z[factor.index] = UNSEEN_DISTANCE
    batch = np.stack([z, z])
    return ProbeStates("craftax", z_reset=batch, z_prev=batch, z_next=batch)


def test_craftax_runs_the_floor_analysis_before_requirements() -> None:
    skills = {
        "Collect Wood": {
            "gain": gain("wood"),
            "p1": {"floor_availability": [0]},
            "p2": {"requirements": {}, "consumption": {}, "ephemeral": False},
            "p3": {
                "termination": [{"factor": "wood", "op": "ge", "target": "lambda n: n"}],
                "reward": {"sparse": "wood"},
            },
        },
        "Enter Dungeon": {
            "gain": {
                **gain("achievement:ENTER_DUNGEON", "achievement", ONE),
                **gain("level:player_level", "level", ONE),
            },
            "p1": {"floor_availability": [0]},
            "p2": {"requirements": {"wood": ONE}, "consumption": {}, "ephemeral": False},
            "p3": {
                "termination": [{"factor": "level:player_level", "op": "ge", "target": ONE}],
                "reward": {
                    "sparse": "level:player_level",
                    "dense": {"factor": "closest:LADDER_DOWN", "coefficient": 0.01},
                },
            },
        },
    }
    world = World(skills)
    client, provider = client_for(world)
    result = propose_kb(client, "craftax", TUTORIAL, probe=craftax_probe())
    assert [s.skill_name for s in result.kb.skills] == ["Collect Wood", "Enter Dungeon"]
    order = [(p, s) for p, s, _ in world.seen if p in ("floors", "p2")]
    assert order == [
        ("floors", "Collect Wood"),
        ("p2", "Collect Wood"),
        ("floors", "Enter Dungeon"),
        ("p2", "Enter Dungeon"),
    ]
    assert "`floor_availability`" in provider.requests[0].messages[0].content  # Phase 1
    p2_prompts = [r.messages[0].content for r in provider.requests if phase_of(r) == "p2"]
    assert "FLOOR NOTE for Enter Dungeon" in p2_prompts[1]
    assert '"floor_availability"' in p2_prompts[1] and "level:player_level" in p2_prompts[1]
    templates = result.report.templates
    assert templates["phase2_floors"] == "phase2_floors_craftax.v1"
    assert templates["phase2_requirements"] == "phase2_requirements_craftax.v1"
    assert result.report.usage["phases"]["phase2_floors"]["calls"] == 2
    assert "enter_dungeon" in result.kb.goals


# ----------------------------------------------------------------------------- CLI


def test_cli_llm_none_copies_the_bundled_kb_and_refuses_to_overwrite(invoke, tmp_path) -> None:
    out = tmp_path / "kb.json"
    result = invoke("kb", "propose", "--env", "classic", "--llm", "none", "--out", str(out))
    assert result.exit_code == 0, result.output
    assert "--llm none" in result.stdout and "hand-written" in result.stdout
    kb = parse_kb(json.loads(out.read_text()))
    assert kb.provenance.startswith("Copied by `scalar kb propose --llm none`")
    report = json.loads((tmp_path / "kb.report.json").read_text())
    assert report["model"] == "none" and len(report["kept"]) == len(kb.skills)
    before = out.read_text()
    again = invoke("kb", "propose", "--llm", "none", "--out", str(out))
    assert again.exit_code == 2
    assert again.stderr.startswith("error: ") and "already exists" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1 and out.read_text() == before
    forced = invoke(
        "kb", "propose", "--env", "craftax", "--llm", "none", "--out", str(out), "--force"
    )
    assert forced.exit_code == 0 and parse_kb(json.loads(out.read_text())).env == "craftax"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_cli_bad_input_is_one_error_line(invoke, tmp_path) -> None:
    out = str(tmp_path / "kb.json")
    for args in (("--env", "minecraft"), ("--llm", "gpt4")):
        result = invoke("kb", "propose", "--out", out, *args)
        assert result.exit_code == 2 and result.stderr.startswith("error: "), result.output
    assert not (tmp_path / "kb.json").exists()


def test_cli_llm_run_writes_kb_report_and_uses_sidecar_paths(
    invoke, tmp_path, monkeypatch, classic_probe
) -> None:
    import scalar.llm
    import scalar.llm.checks

    world = World(SKILLS)
    world.override[("p3", "Make Stone Pickaxe")] = [CODE_ANSWERS[0]]
    options: dict = {}

    def fake_make_client(spec, **kwargs):
        options.update(spec=spec, **kwargs)
        return client_for(world)[0]

    monkeypatch.setattr(scalar.llm, "make_client", fake_make_client)
    monkeypatch.setattr(scalar.llm.checks, "probe_states", lambda env: classic_probe)
    out = tmp_path / "gen.json"
    result = invoke("kb", "propose", "--llm", "openai:gpt-4o-mini", "--out", str(out))
    assert result.exit_code == 0, result.output
    assert options["spec"] == "openai:gpt-4o-mini"
    assert options["cache_path"] == tmp_path / "gen.llm-cache.sqlite"
    assert options["log_path"] == tmp_path / "gen.llm-calls.jsonl"
    kb = parse_kb(json.loads(out.read_text()))
    assert len(kb.skills) == len(SKILLS) - 1
    report = json.loads((tmp_path / "gen.report.json").read_text())
    assert report["discarded"][0]["skill"] == "Make Stone Pickaxe"
    assert (
        "Make Stone Pickaxe  discarded" in result.stdout and "4 kept, 1 discarded" in result.stdout
    )

    world.override[("p1", "")] = ["not json"]
    failed = invoke("kb", "propose", "--llm", "openai:x", "--out", str(tmp_path / "bad.json"))
    assert failed.exit_code == 2 and "error: phase 1 (skill extraction) failed" in failed.stderr
    assert not (tmp_path / "bad.json").exists()


def test_pipeline_over_the_real_openai_client_survives_transport_faults(
    classic_probe, openai_server, network_guard, tmp_path, monkeypatch
) -> None:
    """The real SDK against the local server: 429, 500, a stall, a malformed body and an
    unsafe answer on the way; the KB comes out, then replays offline with no request."""
    from scalar.llm.base import Message
    from scalar.llm.cache import ResponseCache
    from scalar.llm.providers import OpenAIProvider

    monkeypatch.chdir(tmp_path)
    world = World(SKILLS)
    world.override[("p3", "Collect Stone")] = CODE_ANSWERS[:1] * 3  # never repaired

    def respond(body) -> str:
        turns = [m for m in body["messages"] if m["role"] != "system"]
        return world(Request(tuple(Message(m["role"], m["content"]) for m in turns)))

    openai_server.status(429, {"error": {"message": "slow down"}}, {"retry-after": "0"})
    openai_server.status(500, {"error": {"message": "boom"}})
    openai_server.stall(2.0)
    openai_server.malformed()
    openai_server.responder = respond
    cache = ResponseCache(tmp_path / "cache.sqlite")

    def client(offline: bool) -> LLMClient:
        provider = OpenAIProvider(
            "test-model",
            base_url=openai_server.base_url,
            api_key="sk-test-SECRET123",
            timeout_s=0.5,
        )
        return LLMClient(
            provider,
            cache=cache,
            offline=offline,
            sleep=lambda _: None,
            log_path=tmp_path / "calls.jsonl",
        )

    online = client(offline=False)
    first = propose_kb(online, "classic", TUTORIAL, probe=classic_probe)
    names = [s.skill_name for s in first.kb.skills]
    # Collect Stone's reward stayed code; Make Stone Pickaxe then needs stone nobody gains
    assert names == ["Collect Wood", "Place Table", "Make Wood Pickaxe"]
    assert discarded(first)["Collect Stone"][0] == "phase3_reward"
    assert "Make Stone Pickaxe" in discarded(first)
    assert not (tmp_path / "MARKER").exists()
    requests = len(openai_server.requests)
    assert not openai_server.script  # every fault was served, and retried past
    assert online.network_calls == requests
    offline = client(offline=True)
    second = propose_kb(offline, "classic", TUTORIAL, probe=classic_probe)
    assert second.kb.skills == first.kb.skills
    assert offline.network_calls == 0 and len(openai_server.requests) == requests
    assert "SECRET123" not in (tmp_path / "calls.jsonl").read_text()
    network_guard.assert_loopback_only()
