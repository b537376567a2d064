"""The run-directory race, run in a process of its own: ``python racer.py DIR N``.

N times, two forked processes create a run in DIR/race-I at the same moment; one JSON
line per race gives what each said ("owner" or "refused") and their pids. This process
imports RunDir and nothing else: forking a pytest worker that holds JAX and compiled
Craftax costs about 0.5 s a race, forking this one a few milliseconds."""

import json
import multiprocessing as mp
import os
import sys

from scalar.experiments.rundir import RunDir, RunDirError


def create(path: str, go, out) -> None:
    go.wait()
    try:
        RunDir.create(path, {"algo": "ppo-fc", "who": os.getpid()})
        out.put("owner")
    except RunDirError:
        out.put("refused")


def main(base: str, count: int) -> None:
    ctx = mp.get_context("fork")
    for i in range(count):
        path = os.path.join(base, f"race-{i}")
        go, out = ctx.Event(), ctx.Queue()
        racers = [ctx.Process(target=create, args=(path, go, out)) for _ in "ab"]
        for p in racers:
            p.start()
        go.set()
        for p in racers:
            p.join(30)
        said = sorted(out.get(timeout=5) for _ in racers)
        print(json.dumps({"path": path, "said": said, "pids": [p.pid for p in racers]}))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
