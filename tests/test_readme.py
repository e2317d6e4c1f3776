"""The README's Python blocks run as written, in order, in a fresh folder (slow: they train for real)."""

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


def test_the_readme_has_python_blocks():
    assert len(_python_blocks()) >= 2


@pytest.mark.slow
def test_the_readme_python_blocks_run_in_order(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for block in _python_blocks():
        exec(compile(block, "README.md", "exec"), namespace)
    assert (tmp_path / "m.zip").is_file()
    assert (tmp_path / "m_policy.zip").stat().st_size < (tmp_path / "m.zip").stat().st_size
