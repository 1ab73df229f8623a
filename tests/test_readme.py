"""The README's Python examples run as written (a stale README is a bug)."""

import pathlib
import re

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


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
