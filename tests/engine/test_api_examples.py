"""Every Python example of docs/api.md runs as it stands."""

import re
from pathlib import Path

import pytest

from tests.helpers import ROOT

EXAMPLES = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "api.md").read_text(), flags=re.S)


def test_the_api_document_has_examples():
    assert len(EXAMPLES) >= 4


@pytest.mark.parametrize("index", range(len(EXAMPLES)))
def test_example_runs(index, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    exec(compile(EXAMPLES[index], f"docs/api.md example {index + 1}", "exec"), {"__name__": "__example__"})
    assert Path.cwd() == tmp_path
