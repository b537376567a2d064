"""Metric sinks: the training loop hands each logged record to every sink it is given."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Protocol

from scalar.experiments.rundir import RunDir


class Sink(Protocol):
    def write(self, record: dict) -> None: ...

    def close(self) -> None: ...


def _is_number(value) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return not (isinstance(value, float) and math.isnan(value))


def _scalars(record: dict, prefix: str = ""):
    for key, value in record.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            yield from _scalars(value, f"{name}/")
        elif _is_number(value):
            yield name, value


class JsonlSink:
    """Appends each record to RUN_DIR/metrics.jsonl."""

    def __init__(self, run: RunDir):
        self.run = run

    def write(self, record: dict) -> None:
        self.run.append_metrics(record)

    def close(self) -> None:
        pass


class TensorBoardSink:
    """TensorBoard events under RUN_DIR/tb, one scalar per numeric field."""

    def __init__(self, logdir: Path, step_key: str = "frames"):
        from tensorboardX import SummaryWriter

        self.writer = SummaryWriter(str(logdir))
        self.step_key = step_key

    def write(self, record: dict) -> None:
        step = int(record.get(self.step_key, 0))
        for name, value in _scalars(record):
            if name != self.step_key:
                self.writer.add_scalar(name, value, step)

    def close(self) -> None:
        self.writer.close()


class WandbSink:
    """Weights & Biases, only when asked for (``--wandb PROJECT``)."""

    def __init__(self, project: str, config: dict, run_dir: Path):
        try:
            import wandb
        except ImportError as err:
            raise RuntimeError("wandb is not installed; pip install 'scalar[wandb]'") from err
        self.run = wandb.init(project=project, config=config, dir=str(run_dir))

    def write(self, record: dict) -> None:
        self.run.log(dict(_scalars(record)), step=int(record.get("frames", 0)))

    def close(self) -> None:
        self.run.finish()
