"""The persistent compilation cache's settings and the compile report
(``SCALAR_COMPILE_REPORT``) that says where a suite's compilation time goes."""

import json
import os
import subprocess
import sys

import pytest

from scalar import jaxcache


def test_min_compile_secs_reads_the_environment(monkeypatch):
    monkeypatch.delenv("SCALAR_JAX_CACHE_MIN_SECS", raising=False)
    assert jaxcache.min_compile_secs() == 1.0
    monkeypatch.setenv("SCALAR_JAX_CACHE_MIN_SECS", "0")
    assert jaxcache.min_compile_secs() == 0.0
    for bad in ("soon", "-1", "nan"):
        monkeypatch.setenv("SCALAR_JAX_CACHE_MIN_SECS", bad)
        with pytest.raises(ValueError, match="SCALAR_JAX_CACHE_MIN_SECS must be"):
            jaxcache.min_compile_secs()


def test_a_bad_cache_setting_stops_the_cli_before_it_makes_a_run(tmp_path):
    env = {**os.environ, "SCALAR_JAX_CACHE_MIN_SECS": "soon"}
    out = tmp_path / "run"
    argv = ["baseline", "ppo-fc", "--frames", "256", "--preset", "smoke", "--out", str(out)]
    proc = subprocess.run(
        [sys.executable, "-m", "scalar", *argv], env=env, capture_output=True, text=True
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "error: SCALAR_JAX_CACHE_MIN_SECS must be a number of seconds, got 'soon'"
    ]
    assert not out.exists()


def test_the_tests_cache_every_program():
    """tests/conftest.py writes even sub-second programs to the cache, so that a second
    test process (a worker, a CLI child) finds them compiled."""
    import jax

    assert os.environ["SCALAR_JAX_CACHE_MIN_SECS"] == "0"
    assert jax.config.jax_persistent_cache_min_compile_time_secs == 0.0


def test_a_process_writes_its_compilations_and_they_sum_by_program(tmp_path):
    report, cache = tmp_path / "report", tmp_path / "cache"
    code = (
        "from scalar import jaxcache; jaxcache.enable(); jaxcache.label = 'probe';"
        "import jax, jax.numpy as jnp;"
        "jax.jit(lambda x: jnp.sin(x) * 2)(jnp.ones(3)).block_until_ready()"
    )
    env = {**os.environ, "SCALAR_COMPILE_REPORT": str(report), "SCALAR_JAX_CACHE": str(cache)}
    for _ in range(2):  # the second process finds the program in the cache
        subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=120)
    files = sorted(report.glob("compile-*.jsonl"))
    assert len(files) == 2
    first, second = ([json.loads(x) for x in f.read_text().splitlines()] for f in files)
    kinds = {e["kind"] for e in first + second}
    assert {"trace", "lower", "compile"} <= kinds and "saved" in kinds
    assert all(e["label"] == "probe" for e in first + second)
    assert any(e["fun"] == "jit(<lambda>)" for e in first if e["kind"] == "compile")
    text = jaxcache.summarise(report)
    assert text.startswith("total ") and "jit(<lambda>)" in text and "probe" in text
