"""Every CLI failure is one line and an exit code, and nothing is written (issue 15).

In-process through ``dpdjax.cli.main`` (fast); only the closed-pipe case needs a real
pipe and runs a subprocess. Exit codes as documented in ``dpdjax --help``: 0 done,
2 bad input, 3 blow-up, 130 interrupted, 141 output pipe closed.
"""

import importlib.metadata
import os
import pathlib
import shutil
import subprocess
import sys
import time

import pytest

from dpdjax import cli

ROOT = pathlib.Path(__file__).resolve().parents[1]


def snapshot(folder: pathlib.Path) -> dict:
    """Every path under ``folder`` with its bytes (None for folders)."""
    return {p: (None if p.is_dir() else p.read_bytes()) for p in folder.rglob("*")}


def one_error_line(capsys, prefix="error: ") -> str:
    """The single stderr line, which must start with ``prefix``; stdout must be empty."""
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(prefix), err
    return lines[0]


@pytest.fixture
def blocker(tmp_path, monkeypatch):
    """A regular file that a requested output path treats as a folder."""
    monkeypatch.chdir(tmp_path)          # a relative default output would land here too
    path = tmp_path / "blocker"
    path.write_text("not a folder\n")
    return path


@pytest.fixture
def locked(tmp_path, monkeypatch):
    """A folder that cannot be written. Root ignores permission bits, so there the
    permission check (os.access) is told the truth that chmod cannot enforce."""
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "locked"
    path.mkdir()
    path.chmod(0o500)
    if os.access(path, os.W_OK):
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if pathlib.Path(p)
                            == path else real(p, mode, **kw))
    yield path
    path.chmod(0o700)


@pytest.fixture
def quick_config(tmp_path):
    shutil.copy(ROOT / "configs" / "quick.toml", tmp_path / "quick.toml")
    return tmp_path / "quick.toml"


@pytest.fixture
def no_build(monkeypatch):
    """Make building the system fail loudly: the output check must come first."""
    import dpdjax.system

    def refuse(*args, **kwargs):
        raise AssertionError("the system was built before the output path was checked")

    monkeypatch.setattr(dpdjax.system, "build_system", refuse)
    monkeypatch.setattr(dpdjax.system, "build_for_checkpoint", refuse)


# ------------------------------------------------------------------ mesh --out
def test_mesh_out_under_a_file(blocker, tmp_path, capsys):
    # The parent of the output is a regular file: writing must fail, so it is bad input
    # (2), reported before the mesh is generated; the file is left as it was.
    before = snapshot(tmp_path)
    assert cli.main(["mesh", "emb", "--out", str(blocker / "sub" / "shell.off")]) == 2
    line = one_error_line(capsys, "error: output: ")
    assert "is a file, not a folder; allowed: " in line and str(blocker) in line
    assert snapshot(tmp_path) == before


def test_mesh_out_in_unwritable_folder(locked, tmp_path, capsys):
    # A folder without write permission cannot take the file: bad input (2), nothing made.
    before = snapshot(tmp_path)
    assert cli.main(["mesh", "sheet", "--out", str(locked / "sheet.ply")]) == 2
    line = one_error_line(capsys, "error: output: ")
    assert "is not writable; allowed: " in line
    assert snapshot(tmp_path) == before


def test_mesh_out_exists(tmp_path, monkeypatch, capsys):
    # Never overwrite without --force: 2, and the existing file keeps its bytes.
    monkeypatch.chdir(tmp_path)
    (tmp_path / "old.off").write_text("keep me\n")
    before = snapshot(tmp_path)
    assert cli.main(["mesh", "emb", "--out", "old.off"]) == 2
    assert "exists; allowed: " in one_error_line(capsys, "error: output: ")
    assert snapshot(tmp_path) == before


def test_mesh_out_unknown_suffix(tmp_path, monkeypatch, capsys):
    # Only .off and .ply can be written; checked first, so not even the folder is made.
    monkeypatch.chdir(tmp_path)
    assert cli.main(["mesh", "emb", "--out", "new/shell.stl"]) == 2
    assert "allowed: .off or .ply" in one_error_line(capsys, "error: output: ")
    assert snapshot(tmp_path) == {}


# ------------------------------------------------------------------ run --out
def test_run_out_under_a_file(blocker, quick_config, tmp_path, no_build, capsys):
    # Same rule for run, and before the system is built (no_build would raise; the
    # build takes minutes, so the check must be cheap): 2, nothing written.
    before = snapshot(tmp_path)
    start = time.perf_counter()
    assert cli.main(["run", str(quick_config), "--out", str(blocker / "run.h5")]) == 2
    assert time.perf_counter() - start < 20
    line = one_error_line(capsys, "error: output: ")
    assert "is a file, not a folder; allowed: " in line
    assert snapshot(tmp_path) == before


def test_run_out_in_unwritable_folder(locked, quick_config, tmp_path, no_build, capsys):
    # A folder without write permission: 2 before the build, nothing written.
    before = snapshot(tmp_path)
    assert cli.main(["run", str(quick_config), "--out", str(locked / "deep" / "r.h5"),
                     "--force"]) == 2
    assert "is not writable; allowed: " in one_error_line(capsys, "error: output: ")
    assert snapshot(tmp_path) == before


def test_run_out_is_a_folder(quick_config, tmp_path, monkeypatch, no_build, capsys):
    # A folder cannot be replaced by the HDF5 file, --force or not: 2, folder untouched.
    monkeypatch.chdir(tmp_path)
    (tmp_path / "res.h5").mkdir()
    before = snapshot(tmp_path)
    assert cli.main(["run", str(quick_config), "--out", "res.h5", "--force"]) == 2
    assert "is a folder; allowed: " in one_error_line(capsys, "error: output: ")
    assert snapshot(tmp_path) == before


# ------------------------------------------------------------------ interrupts, pipes
def test_keyboard_interrupt_is_one_line(monkeypatch, capsys):
    # Ctrl-C outside run's own handler (e.g. while importing or building) must not
    # print a traceback: the documented line 'interrupted' and 128 + SIGINT = 130.
    import dpdjax.units

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(dpdjax.units, "derive_parameters", interrupt)
    assert cli.main(["params", "emb"]) == 130
    assert one_error_line(capsys, "interrupted") == "interrupted"


def test_closed_pipe_is_quiet(tmp_path):
    # `dpdjax params emb --json | head -0`: the reader is gone before the first write.
    # A real pipe whose read end is closed makes that deterministic. Expected: no
    # traceback and no 'Exception ignored' from the interpreter's final flush (empty
    # stderr), exit 141 = 128 + SIGPIPE, as a C tool killed by the signal reports.
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run([sys.executable, "-m", "dpdjax.cli", "params", "emb", "--json"],
                              stdout=write_end, stderr=subprocess.PIPE, cwd=tmp_path,
                              timeout=60)
    finally:
        os.close(write_end)
    assert proc.stderr.decode() == ""
    assert proc.returncode == 141
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ help and version
def test_version(capsys):
    # --version prints the installed distribution's version and exits 0.
    with pytest.raises(SystemExit) as info:
        cli.main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"dpdjax {importlib.metadata.version('dpdjax')}"



def test_python_dash_m_runs_the_same_command_line():
    # `python -m dpdjax` is the `dpdjax` script: same version line, same exit code 2 and
    # one-line error for a missing config.
    done = subprocess.run([sys.executable, "-m", "dpdjax", "--version"], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0
    assert done.stdout.strip() == f"dpdjax {importlib.metadata.version('dpdjax')}"
    bad = subprocess.run([sys.executable, "-m", "dpdjax", "run", "no/such.toml"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.startswith("error: ")
    assert len(bad.stderr.strip().splitlines()) == 1


def test_help_lists_exit_codes_and_every_argument_has_help():
    # The exit codes are those of run.py's docstring (plus the pipe code); an argument
    # without help shows up in --help as a bare name, which is what issue 15 forbids.
    parser = cli.build_parser()
    text = parser.format_help()
    for code in ("0    done", "2    bad input", "3    blow-up", "130  interrupted", "141"):
        assert code in text
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) == {"params", "mesh", "run", "info", "fit"}
    for name, p in sub.choices.items():
        for action in p._actions:
            assert action.help, f"dpdjax {name}: {action.dest} has no help"
