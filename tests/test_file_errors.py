"""Bad input files for `dpdjax info` and `dpdjax run --restart`: one `error:` line each.

The checkpoint and trajectory are written by the real `write_checkpoint` and
`TrajectoryWriter`, fed small stand-ins for the `dpdjax.runner.Job` and its state (only
the attributes the writers read), so no system is built and no step is run.
"""

import hashlib
import shutil
import types

import h5py
import numpy as np
import pytest

from dpdjax import io
from dpdjax.cli import main
from dpdjax.config import parse_config

CONFIG = """
[system]
shell = "emb"
box = [11.0, 11.0, 11.0]
seed = 3
[shell]
level = 3
[run]
steps = 200
dt = 1e-4
"""

N, NV, STEP = 4000, 50, 123456789     # 4000 beads: /velocities is 96 KB, one 96 KB chunk


def _fakes():
    config = parse_config(CONFIG)
    rng = np.random.default_rng(0)
    system = types.SimpleNamespace(
        config=config, box=np.array([11.0, 11.0, 11.0]), n_beads=N, n_vertices=NV,
        params=types.SimpleNamespace(species=("water", "gas", "shell")),
        gas_calibration={"passes": []}, species=rng.integers(0, 3, N).astype(np.int32),
        masses=np.ones(N), dtype="float64", gas_index=np.arange(10),
        shell=types.SimpleNamespace(mesh=types.SimpleNamespace(
            triangles=rng.integers(0, NV, (96, 3)).astype(np.int32),
            vertices=rng.random((NV, 3)), groups={"all": np.arange(NV), "none": np.arange(0)})))
    job = types.SimpleNamespace(config=config, system=system, dt=1e-4,
                                driver=types.SimpleNamespace(stats=types.SimpleNamespace(
                                    extra_capacity=7)),
                                sim=types.SimpleNamespace(
                                    shell_vertices=lambda x: np.asarray(x)[:NV]))
    arrays = {k: rng.random((N, 3)) for k in ("positions", "velocities", "forces",
                                               "displacement")}
    # a `dpdjax.simulate.State`: the integrator state and the neighbor list
    state = types.SimpleNamespace(
        step=STEP, seed=5, md=types.SimpleNamespace(step=STEP, seed=5, **arrays),
        # not a cell list (no update_fn of dpdjax.dpd.cell_list): no saved list capacity
        pairs=types.SimpleNamespace(reference_position=rng.random((N, 3)),
                                    neighbors=types.SimpleNamespace(update_fn=None)),
        positions=arrays["positions"], velocities=arrays["velocities"])
    return job, state


@pytest.fixture
def files(tmp_path):
    """A checkpoint, a 3-frame trajectory and its XDMF, and the config, in tmp_path."""
    job, state = _fakes()
    ckpt = io.write_checkpoint(tmp_path / "c.ckpt.h5", job, state)
    traj = tmp_path / "t.h5"
    with io.TrajectoryWriter(traj, job) as writer:
        for k in range(3):
            writer.write_frame(job, types.SimpleNamespace(
                step=50 * k, positions=state.positions + k, velocities=state.velocities))
        writer.append_observables({"step": np.array([25, 50]), "volume": np.array([1., 2.])})
        writer.append_leaks(50, {"gas_outside": 0, "water_inside": 1, "water_candidates": 2})
    xdmf = io.write_xdmf(traj)
    config = tmp_path / "c.toml"
    config.write_text(CONFIG)
    return types.SimpleNamespace(ckpt=ckpt, traj=traj, xdmf=xdmf, config=config, job=job,
                                 state=state, dir=tmp_path)


def _snapshot(folder):
    return {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(folder.rglob("*"))
            if p.is_file()}


def _cli_error(capsys, argv, folder) -> str:
    """Run the CLI; the single stderr line, after checking exit 2, nothing on stdout and
    no file in ``folder`` changed, added or removed."""
    before = _snapshot(folder)
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), captured.err
    assert captured.out == ""
    assert _snapshot(folder) == before
    return lines[0]


def _restart_argv(f, restart):
    return ["run", str(f.config), "--restart", str(restart), "--out", str(f.dir / "o.h5"),
            "--quiet"]


def _zero_inside(path, dataset, size=64 * 1024):
    """Zero ``size`` bytes (at most the chunk) inside the stored data of ``dataset``."""
    with h5py.File(path, "r") as f:
        info = f[dataset].id.get_chunk_info(0)
    size = min(size, info.size - 8)
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + 4)
        fh.write(bytes(size))
    return size


def test_written_files_carry_checksums_and_read_back(files):
    # The writers must put a Fletcher-32 filter on every non-empty dataset (otherwise
    # damage would go unnoticed) and the round trip must stay exact (a restart is
    # bit-identical only if the arrays come back unchanged).
    for path in (files.ckpt, files.traj):
        with h5py.File(path, "r") as f:
            names = []
            f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
            assert names and all(f[n].fletcher32 for n in names if f[n].size), path
            assert "text_sha256" in f.attrs
    data = io.read_checkpoint(files.ckpt)
    for k in ("positions", "velocities", "forces", "displacement"):
        assert np.array_equal(data[k], getattr(files.state.md, k)), k
    assert np.array_equal(data["reference_position"], files.state.pairs.reference_position)
    assert (data["step"], data["seed"], data["extra_capacity"], data["gas_count"]) == (
        STEP, 5, 7, 10)
    assert data["config"] == files.job.config.source
    assert "checksums: all datasets and attributes verified" in io.summarize(files.ckpt)
    text = io.summarize(files.traj)
    assert "3 frames" in text and "checksums: all" in text and "datasets and the attr" in text


def test_old_checkpoint_without_checksums_still_reads(files, tmp_path):
    # Checkpoints written before checksums existed must stay usable for --restart (no
    # data is lost by upgrading); `info` says they are unprotected.
    old = tmp_path / "old.ckpt.h5"
    with h5py.File(files.ckpt, "r") as src, h5py.File(old, "w") as f:   # the old layout
        for k, v in src.attrs.items():
            if k != "text_sha256":
                f.attrs[k] = v
        for k in src:
            f[k] = src[k][()]
    assert io.read_checkpoint(old)["step"] == STEP
    assert "no checksums" in io.summarize(old)


def test_damaged_checkpoint_dataset_is_refused(files, capsys):
    # 64 KiB of zeros inside /velocities: only its checksum can tell (the file structure
    # is intact), so read_checkpoint, info and --restart must all name that dataset.
    assert _zero_inside(files.ckpt, "velocities") == 64 * 1024
    with pytest.raises(io.OutputError, match=r"c\.ckpt\.h5: dataset /velocities is damaged"):
        io.read_checkpoint(files.ckpt)
    for argv in (["info", str(files.ckpt)], _restart_argv(files, files.ckpt)):
        line = _cli_error(capsys, argv, files.dir)
        assert str(files.ckpt) in line and "dataset /velocities is damaged" in line, line


def test_damaged_trajectory_dataset_is_refused(files, capsys):
    # Frame positions zeroed inside an appended (resizable) dataset's chunk: info reads
    # every dataset, so it must refuse the file and name /frames/positions rather than
    # print a summary.
    _zero_inside(files.traj, "frames/positions", 1000)
    line = _cli_error(capsys, ["info", str(files.traj)], files.dir)
    assert str(files.traj) in line and "dataset /frames/positions is damaged" in line, line


def test_damaged_attributes_are_refused(files, capsys):
    # The step attribute lives in a checksummed HDF5 object header; the config text in
    # HDF5's global heap, covered by text_sha256. Flipping a bit of either must refuse
    # the restart (a wrong step or config would silently continue another run).
    raw = bytearray(files.ckpt.read_bytes())
    at = raw.find(np.int64(STEP).tobytes())
    assert at > 0 and raw.find(np.int64(STEP).tobytes(), at + 1) < 0
    raw[at] ^= 1
    flipped = files.dir / "step.ckpt.h5"
    flipped.write_bytes(bytes(raw))
    line = _cli_error(capsys, _restart_argv(files, flipped), files.dir)
    assert str(flipped) in line and "checksum" in line, line
    raw = bytearray(files.ckpt.read_bytes())
    at = raw.find(b'shell = "emb"')
    raw[at + 9] = ord("g")                       # "emb" -> "gmb", same length
    edited = files.dir / "text.ckpt.h5"
    edited.write_bytes(bytes(raw))
    for argv in (["info", str(edited)], _restart_argv(files, edited)):
        line = _cli_error(capsys, argv, files.dir)
        assert "attributes config, config_json are damaged (checksum mismatch)" in line


def _make_case(f, case):
    """The bad file of ``case`` and a fragment its error line must hold."""
    d = f.dir
    if case == "text":
        path = d / "README.md"
        path.write_text("# dpdjax\n\nA JAX DPD simulator.\n")
        return path, "not an HDF5 file"
    if case == "directory":
        (d / "folder").mkdir()
        return d / "folder", "is a directory"
    if case == "missing":
        return d / "missing.h5", "does not exist"
    if case == "truncated":
        path = d / "half.ckpt.h5"
        raw = f.ckpt.read_bytes()
        path.write_bytes(raw[:len(raw) // 2])
        return path, "truncated"
    if case == "header":
        path = d / "header.ckpt.h5"
        path.write_bytes(bytes(512) + f.ckpt.read_bytes()[512:])
        return path, "no HDF5 signature"
    if case == "xdmf":
        return f.xdmf, "XDMF index"
    if case == "empty-hdf5":
        path = d / "empty.h5"
        with h5py.File(path, "w"):
            pass
        return path, "format 'missing'"
    if case == "no-dataset":
        path = d / "nodata.ckpt.h5"
        shutil.copy(f.ckpt, path)
        with h5py.File(path, "r+") as h:
            del h["forces"]
        return path, "has no dataset /forces"
    if case == "no-attribute":
        path = d / "noattr.ckpt.h5"
        shutil.copy(f.ckpt, path)
        with h5py.File(path, "r+") as h:
            del h.attrs["seed"]
        return path, "has no attribute 'seed'"
    raise AssertionError(case)


CASES = ["text", "directory", "missing", "truncated", "header", "xdmf", "empty-hdf5",
         "no-dataset", "no-attribute"]


@pytest.mark.parametrize("command", ["info", "restart"])
@pytest.mark.parametrize("case", CASES)
def test_bad_file_is_one_error_line(files, capsys, case, command):
    # Each problem must end as exit code 2 and one `error:` line naming the file and
    # the problem (what a user needs to fix it), with no traceback, and must leave every
    # existing file as it was (a failed command is never allowed to write).
    path, fragment = _make_case(files, case)
    argv = ["info", str(path)] if command == "info" else _restart_argv(files, path)
    line = _cli_error(capsys, argv, files.dir)
    assert line.startswith(f"error: {command}: {path}"), line
    assert fragment in line and "allowed: " in line, line


def test_trajectory_is_not_a_checkpoint(files, capsys):
    # A run's trajectory is valid HDF5 but not a restart file: --restart must say so
    # (its format) instead of failing on a missing dataset.
    line = _cli_error(capsys, _restart_argv(files, files.traj), files.dir)
    assert "is not a dpdjax checkpoint (format 'dpdjax-trajectory-1')" in line, line


def test_digest_is_sha256_of_the_text(files):
    # text_sha256 must be a plain SHA-256 of the named attributes, so it can be checked
    # without dpdjax (documented format, not an implementation detail).
    with h5py.File(files.ckpt, "r") as f:
        h = hashlib.sha256()
        for name in ("config", "config_json"):
            h.update(name.encode() + b"\0" + f.attrs[name].encode() + b"\0")
        assert f.attrs["text_sha256"].decode() == h.hexdigest()
