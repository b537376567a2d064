"""Training with an LLM analyst over the local server, then replaying the run offline."""

from __future__ import annotations

import json
import re

from scalar.algos.scalar.curriculum import train_scalar
from scalar.algos.scalar.learner import ScalarConfig
from scalar.algos.scalar.review import AnalysisConfig
from scalar.algos.scalar.run_analyst import LLMSettings
from scalar.algos.scalar.run_config import TrainRunConfig
from scalar.algos.scalar.spec_history import load_versions
from scalar.envs.craftax import EnvConfig
from scalar.experiments.rundir import RunDir
from scalar.rl.config import PPO_SMOKE


def analyst_model(body) -> str:
    """A stand-in model: asks Place Table for 5 wood, leaves every other skill alone."""
    prompt = body["messages"][-1]["content"]
    name = re.search(r'"skill_name":\s*"([^"]+)"', prompt).group(1)
    answer = {"skill_name": name, "failure_analysis": "scripted", "suggested_prerequisites": []}
    if name == "Place Table":
        answer["updated_requirements"] = {"wood": "lambda n: 5"}
    return json.dumps(answer)


def config(llm: LLMSettings) -> TrainRunConfig:
    # never graduates, always gets failure analysis: one review per skill attempt
    analysis = AnalysisConfig(record_steps=32, max_rounds=1, failure_below=1.01)
    return TrainRunConfig(
        EnvConfig("classic"),
        PPO_SMOKE,
        ScalarConfig(),
        goal="place_table",
        frames_per_skill=8 * 16 * 2,
        graduate_at=1.0,
        analysis=analysis,
        llm=llm,
    )


def test_llm_analysis_restarts_a_skill_and_the_run_replays_with_no_calls(
    tmp_path, openai_server, network_guard
):
    openai_server.responder = analyst_model
    online = LLMSettings("openai:test-model", base_url=openai_server.base_url)
    first = RunDir.create(tmp_path / "online", config(online).to_dict())
    library = train_scalar(config(online), first)
    calls = len(openai_server.requests)
    assert calls >= 3  # Collect Wood, Place Table, Place Table after its restart
    versions = load_versions(first.path)
    assert [(v["skill"], v["diff"]) for v in versions] == [
        ("Place Table", {"requirements": {"wood": ["lambda n: 4", "lambda n: 5"]}})
    ]
    assert versions[0]["analyst"] == "llm" and versions[0]["details"]["cross_check"]
    assert [(r.skill, r.restarts) for r in library.records] == [
        ("Collect Wood", 0),
        ("Place Table", 1),
    ]
    log = [json.loads(line) for line in (first.path / "llm_calls.jsonl").read_text().splitlines()]
    assert len(log) >= calls

    # Replay: same seed, the first run's cache, offline. No request reaches the server.
    cache = str(first.path / "llm_cache.sqlite")
    offline = LLMSettings("openai:test-model", offline=True, cache=cache)
    second = RunDir.create(tmp_path / "replay", config(offline).to_dict())
    replayed = train_scalar(config(offline), second)
    assert len(openai_server.requests) == calls
    again = load_versions(second.path)
    assert [(v["skill"], v["after"]) for v in again] == [(v["skill"], v["after"]) for v in versions]
    assert replayed.kb == library.kb
    network_guard.assert_loopback_only()
