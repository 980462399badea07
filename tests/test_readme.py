"""The README's embedding example runs as written."""

import re

import pytest

from conftest import ROOT


@pytest.mark.slow
def test_readme_embedding_example_runs(monkeypatch, capsys):
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    example = next(b for b in blocks if "add_rearrangement" in b)
    monkeypatch.chdir(ROOT)
    exec(compile(example, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "two forks" in out.lower() and "table" in out  # the prompt
    assert out.count("'fork'") == 2 and "'spoon'" in out and "'knife'" in out  # the slots
