"""The Python examples of the README and the docs pages run as written (a stale example is a bug)."""

import pathlib
import re

import pytest

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


@pytest.mark.slow
def test_readme_python_blocks_run(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "README has no python example"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out").mkdir()
    for block in blocks:
        exec(compile(block, str(README), "exec"), {})


def test_ci_runs_the_readme_test_command_verbatim():
    text = README.read_text()
    commands = re.findall(r"```bash\n(.*?)\n```", text, flags=re.S)
    test_command = [c for c in commands if "pytest" in c]
    assert len(test_command) == 1
    ci = (README.parent / ".ci" / "run").read_text()
    assert test_command[0].strip() in ci


@pytest.mark.parametrize("page", [
    "membrane.md",
    pytest.param("coupled.md", marks=pytest.mark.slow),   # a gradient through a coupled run, ~30 s
])
def test_docs_python_blocks_run(page, tmp_path, monkeypatch):
    """The python examples of the docs pages run as written, like the README's."""
    path = README.parent / "docs" / page
    blocks = re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)
    assert blocks, f"{page} has no python example"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out").mkdir()
    for block in blocks:
        exec(compile(block, str(path), "exec"), {})
