"""The README's Python example runs as written (in a scratch directory)."""

from __future__ import annotations

import re
import runpy
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def _python_blocks() -> list[str]:
    section = README.read_text().split("## From Python", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_readme_python_example_runs(tmp_path, monkeypatch, capsys):
    blocks = _python_blocks()
    assert blocks, "the README's 'From Python' section has no python block"
    script = tmp_path / "example.py"
    script.write_text(blocks[0])
    monkeypatch.chdir(tmp_path)
    ns = runpy.run_path(str(script))
    result = ns["result"]
    assert set(result.params) == {"x", "k", "lr", "kind"}
    assert result.interval[0] <= result.score <= result.interval[1]
    assert (tmp_path / "example.db").exists()
    assert "teacher show" in capsys.readouterr().out
