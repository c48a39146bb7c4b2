"""`run.py bench kernels`: its table and JSON rows, help and bad options."""

import json

import pytest

from tests.helpers import run_cli

pytestmark = pytest.mark.slow  # subprocesses / long end-to-end runs: `pytest -m "not slow"` skips them


def run(*args):
    return run_cli("bench", *args)


def test_bench_kernels_writes_json_rows(tmp_path):
    path = tmp_path / "rows.json"
    out = run("kernels", "--populations", "8,16", "--steps", "5", "--repeats", "1", "--json", str(path))
    assert out.returncode == 0, out.stderr
    assert "ratio" in out.stdout
    rows = json.loads(path.read_text())
    assert [row["P"] for row in rows] == [8, 16]
    for row in rows:
        assert set(row) == {"P", "taichi_us", "numpy_us", "ratio"}
        assert all(isinstance(row[key], float) and row[key] > 0 for key in ("taichi_us", "numpy_us", "ratio"))
    assert not [p for p in tmp_path.iterdir() if p.name != "rows.json"]  # no temp file left behind


def test_bench_help_lists_kernels():
    out = run("--help")
    assert out.returncode == 0, out.stderr
    assert "kernels" in out.stdout


def test_bad_populations_is_one_line_error():
    out = run("kernels", "--populations", "8,x")
    assert out.returncode != 0
    assert out.stderr.strip().startswith("error: --populations")
    assert "Traceback" not in out.stderr
