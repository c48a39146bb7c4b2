"""Loggers behind one small interface, TensorBoard event files, the held-out evaluation of --eval-every."""

import pytest

from engine import config as cfg
from engine import runs
from engine.evolve import evolve
from engine.loggers import Loggers, TensorBoardLogger, hparams


class Recorder:
    """A logger of the documented interface that keeps what it is given."""

    def __init__(self):
        self.calls = []

    def start(self, config, out):
        self.calls.append(("start", config.seed, out))

    def log(self, generation, row):
        self.calls.append(("log", generation, row))

    def close(self):
        self.calls.append(("close",))


def small(**options):
    base = {"generations": 4, "repeats": 1, "threads": 1, "task": {"steps": 40}, "strategy": {"population": 6}}
    return cfg.resolve(task="Swimmer-v5", condition="E", options={**base, **options})


def test_held_out_evaluation_is_logged_every_n_generations_and_deterministic(tmp_path):
    config = small(eval_every=2, eval_rollouts=3)
    evolve(config, tmp_path / "a")
    evolve(config, tmp_path / "b")
    log = runs.read_log(tmp_path / "a")
    assert ["eval_return_mean" in row for row in log] == [False, True, False, True]
    assert log[1]["eval_return_std"] >= 0
    assert [r.get("eval_return_mean") for r in log] == [
        r.get("eval_return_mean") for r in runs.read_log(tmp_path / "b")
    ]
    # the training numbers do not depend on whether held-out evaluations run
    evolve(small(), tmp_path / "plain")
    plain = runs.read_log(tmp_path / "plain")
    assert [r["best_fitness"] for r in plain] == [r["best_fitness"] for r in log]


def test_loggers_get_every_row_and_tensorboard_writes_events(tmp_path):
    recorder = Recorder()
    loggers = Loggers([recorder, TensorBoardLogger(tmp_path / "tb")])
    config = small(generations=2)
    loggers.start(config, tmp_path / "run")
    evolve(config, tmp_path / "run", on_generation=lambda p: loggers.log(p.generation, p.row))
    loggers.close()
    kinds = [c[0] for c in recorder.calls]
    assert kinds == ["start", "log", "log", "close"]
    assert recorder.calls[2][2] == runs.read_log(tmp_path / "run")[1]
    events = list((tmp_path / "tb").rglob("events.out.tfevents.*"))
    assert events and all(e.stat().st_size > 0 for e in events)
    flat = hparams(config)
    assert flat["policy.window"] == 10 and flat["task.id"] == "Swimmer-v5"


@pytest.mark.parametrize("bad", ["eval_every=-1", "eval_rollouts=0"])
def test_bad_evaluation_settings_name_the_key(bad):
    with pytest.raises(cfg.ConfigError, match=bad.split("=")[0]):
        cfg.resolve(assignments=(bad,))
