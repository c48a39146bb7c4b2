"""Where a run's numbers go besides its log.jsonl: TensorBoard, Weights & Biases, MLflow.

A logger is any object with three methods (the evolution loop's `on_generation` calls the second)::

    class MyLogger:
        def start(self, config: EvolveConfig, out: Path) -> None   # the hyperparameters, once
        def log(self, generation: int, row: dict) -> None          # one log.jsonl row per generation
        def close(self) -> None

`row` holds best/mean/median fitness, best_so_far, sigma_mean, diverged, env_steps, wall_s,
env_steps_per_s and, every eval_every generations, eval_return_mean / eval_return_std (the best genome
so far on held-out seeds). `Loggers` fans one call out to several; `python run.py evolve --tensorboard
DIR --wandb PROJECT --mlflow EXPERIMENT` builds them. Each backend is an optional extra
(`pip install -e ".[tensorboard]"`, `wandb`, `mlflow`); without it the option says so in one line.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Protocol

__all__ = ["Logger", "Loggers", "LoggerError", "MLflowLogger", "TensorBoardLogger", "WandbLogger", "hparams"]

#: The row's numbers that the loggers plot, in this order.
SCALARS = (
    "best_fitness",
    "mean_fitness",
    "median_fitness",
    "best_so_far",
    "sigma_mean",
    "diverged",
    "env_steps_per_s",
    "eval_return_mean",
    "eval_return_std",
)


class LoggerError(RuntimeError):
    """A logger that cannot start (its package missing): a one-line message."""


class Logger(Protocol):
    def start(self, config: Any, out: Path) -> None: ...

    def log(self, generation: int, row: dict) -> None: ...

    def close(self) -> None: ...


def _require(module: str, extra: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise LoggerError(f"{module} is not installed: pip install {extra}") from None


def hparams(config) -> dict:
    """The config flattened to dotted keys of plain values (what hyperparameter panels take)."""
    from engine.config import to_dict

    out: dict = {}

    def visit(prefix: str, node: Any) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                visit(f"{prefix}{key}.", value)
        else:
            out[prefix[:-1]] = node if isinstance(node, (int, float, str, bool)) else json.dumps(node)

    visit("", to_dict(config))
    return out


def _scalars(row: dict):
    for key in SCALARS:
        value = row.get(key)
        if isinstance(value, (int, float)) and value == value:
            yield key, float(value)


class TensorBoardLogger:
    """Event files under `log_dir` (tensorboardX): the scalars per generation, the config as text and
    hyperparameters."""

    def __init__(self, log_dir: str | Path):
        self.log_dir = Path(log_dir)
        self._writer = None
        self._last: dict = {}

    def start(self, config, out: Path) -> None:
        tensorboardx = _require("tensorboardX", '-e ".[tensorboard]"')
        self._writer = tensorboardx.SummaryWriter(str(self.log_dir))
        self._config = config
        self._writer.add_text("config", "```\n" + json.dumps(hparams(config), indent=1) + "\n```")

    def log(self, generation: int, row: dict) -> None:
        for key, value in _scalars(row):
            self._writer.add_scalar(f"fitness/{key}" if "fitness" in key or "eval" in key else key, value, generation)
        self._last = dict(_scalars(row))

    def close(self) -> None:
        if self._writer is not None:
            metrics = {f"final/{k}": v for k, v in self._last.items()}
            self._writer.add_hparams(hparams(self._config), metrics, name="hparams")
            self._writer.close()
            self._writer = None


class WandbLogger:
    """A Weights & Biases run in `project` (offline unless wandb is logged in)."""

    def __init__(self, project: str):
        self.project = project
        self._run = None

    def start(self, config, out: Path) -> None:
        wandb = _require("wandb", "wandb")
        self._run = wandb.init(project=self.project, name=Path(out).name, config=hparams(config), dir=str(out))

    def log(self, generation: int, row: dict) -> None:
        self._run.log(dict(_scalars(row)), step=generation)

    def close(self) -> None:
        if self._run is not None:
            self._run.finish()
            self._run = None


class MLflowLogger:
    """An MLflow run in `experiment` (tracking URI: MLFLOW_TRACKING_URI, or ./mlruns)."""

    def __init__(self, experiment: str):
        self.experiment = experiment
        self._mlflow = None

    def start(self, config, out: Path) -> None:
        mlflow = _require("mlflow", "mlflow")
        mlflow.set_experiment(self.experiment)
        mlflow.start_run(run_name=Path(out).name)
        mlflow.log_params(hparams(config))
        self._mlflow = mlflow

    def log(self, generation: int, row: dict) -> None:
        self._mlflow.log_metrics(dict(_scalars(row)), step=generation)

    def close(self) -> None:
        if self._mlflow is not None:
            self._mlflow.end_run()
            self._mlflow = None


class Loggers:
    """Several loggers as one."""

    def __init__(self, loggers=()):
        self.loggers = list(loggers)

    def start(self, config, out: Path) -> None:
        for logger in self.loggers:
            logger.start(config, out)

    def log(self, generation: int, row: dict) -> None:
        for logger in self.loggers:
            logger.log(generation, row)

    def close(self) -> None:
        for logger in self.loggers:
            logger.close()
