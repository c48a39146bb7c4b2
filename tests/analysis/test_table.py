"""`run.py table`: the Student-t interval over seeds by hand, the files it writes, cells that mix settings."""

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from engine import config as cfg
from engine.analysis.commands.table import table
from engine.analysis.inputs import AnalysisError
from engine.evolve import evolve
from engine.files import write_json
from tests.helpers import run_cli


@pytest.fixture(scope="module")
def base_run(tmp_path_factory):
    """One tiny Swimmer run (condition E) whose folder the tests copy and edit."""
    out = tmp_path_factory.mktemp("table") / "base"
    config = cfg.resolve(
        task="Swimmer-v5",
        condition="E",
        options={"generations": 3, "repeats": 1, "threads": 1, "task": {"steps": 30}, "strategy": {"population": 6}},
    )
    evolve(config, out)
    return out


def seeded_copy(base, folder, seed, final_best, **config_changes):
    """A copy of the base run with another seed and a log whose final best fitness is final_best."""
    shutil.copytree(base, folder)
    data = json.loads((folder / "config.json").read_text())
    data["seed"] = seed
    for key, value in config_changes.items():
        section, _, name = key.partition(".")
        data[section][name] = value
    write_json(folder / "config.json", data)
    rows = [json.loads(line) for line in (folder / "log.jsonl").read_text().splitlines()]
    rows[-1]["best_fitness"] = final_best
    (folder / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return folder


def test_the_interval_is_students_t_by_hand(base_run, tmp_path):
    runs = [
        seeded_copy(base_run, tmp_path / f"s{seed}", seed, value) for seed, value in ((0, 10.0), (1, 12.0), (2, 17.0))
    ]
    summary = table(runs, tmp_path / "report")
    (row,) = summary["rows"]
    # mean 13, sample sd sqrt(13), t(0.975, 2) = 4.302653: half-width 4.302653 * sqrt(13) / sqrt(3) = 8.95664
    assert row["n"] == 3 and row["mean"] == pytest.approx(13.0)
    assert row["ci95_low"] == pytest.approx(13.0 - 8.95664, abs=1e-4)
    assert row["ci95_high"] == pytest.approx(13.0 + 8.95664, abs=1e-4)
    assert (row["task"], row["controller"], row["paper_mean"]) == ("Swimmer-v5", "E", 363.9)
    with open(tmp_path / "report" / "table.csv") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["task", "controller", "n", "mean", "ci95_low", "ci95_high", "statistic"]
    assert rows[1][:3] == ["Swimmer-v5", "E", "3"] and float(rows[1][4]) == pytest.approx(4.04336, abs=1e-4)
    assert rows[1][6] == "final"
    for name in ("table.md", "table.tex", "curves.png", "index.html", "summary.json"):
        assert (tmp_path / "report" / name).stat().st_size > 0
    assert "363.9 ± 0.3" in (tmp_path / "report" / "table.md").read_text()
    assert r"\toprule" in (tmp_path / "report" / "table.tex").read_text()


def test_other_statistics(base_run, tmp_path):
    runs = [seeded_copy(base_run, tmp_path / f"s{seed}", seed, 1.0) for seed in (0, 1)]
    so_far = table(runs, tmp_path / "a", statistic="best-so-far")["rows"][0]
    logs = [json.loads((r / "log.jsonl").read_text().splitlines()[-1])["best_so_far"] for r in runs]
    assert so_far["mean"] == pytest.approx(np.mean(logs))
    reeval = table(runs, tmp_path / "b", statistic="reeval", rollouts=3)["rows"][0]
    assert np.isfinite(reeval["mean"]) and reeval["statistic"] == "reeval"


def test_a_cell_whose_runs_differ_beyond_the_seed_is_one_line_and_exit_code_2(base_run, tmp_path):
    a = seeded_copy(base_run, tmp_path / "a", 0, 1.0)
    b = seeded_copy(base_run, tmp_path / "b", 1, 2.0, **{"policy.window": 3})
    with pytest.raises(AnalysisError, match="policy.window"):
        table([a, b], tmp_path / "report")
    result = run_cli("table", str(a), str(b), "--out", str(tmp_path / "report"))
    assert result.returncode == 2 and "policy.window" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert run_cli("table", str(tmp_path / "nothing"), "--out", str(tmp_path / "r")).returncode == 2


def test_unfinished_runs_are_left_out_and_listed(base_run, tmp_path):
    done = [seeded_copy(base_run, tmp_path / f"s{seed}", seed, 5.0 + seed) for seed in (0, 1)]
    going = seeded_copy(base_run, tmp_path / "s2", 2, 1000.0)
    rows = (going / "log.jsonl").read_text().splitlines()
    (going / "log.jsonl").write_text(rows[0] + "\n")  # 1 of its 3 generations so far
    summary = table([*done, going], tmp_path / "report")
    (row,) = summary["rows"]
    assert row["n"] == 2 and row["mean"] == pytest.approx(5.5)
    assert summary["unfinished"] == [str(going)]
    assert "1 unfinished run(s) left out" in (tmp_path / "report" / "table.md").read_text()
    with pytest.raises(AnalysisError, match="finished"):
        table([going], tmp_path / "other")


def test_the_committed_reproduction_table_is_remade_from_the_committed_cells(tmp_path):
    # docs/reproduction.md promises that anyone can remake the table from the cells committed beside it
    docs = Path(__file__).resolve().parents[2] / "docs" / "reproduction"
    summary = table([docs / "gymnasium"], tmp_path / "remade")
    assert not summary["unfinished"]
    assert (tmp_path / "remade" / "table.csv").read_text() == (docs / "gymnasium-table" / "table.csv").read_text()
    cells = {(r["task"], r["controller"]): r["n"] for r in summary["rows"]}
    assert len(cells) == 8 and set(cells.values()) == {3}
