"""Output, checkpoints, exact restart, blow-up reports and the run/info commands."""

import dataclasses

import h5py
import jax.numpy as jnp
import numpy as np
import pytest

from dpdjax import io
from dpdjax.config import parse_config
from dpdjax.system import build_system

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
equilibrate_steps = 0      # lattice start: these tests check the builder, not the start
chunk_steps = 50
sample_every = 25
frame_every = 50
checkpoint_every = 50
leak_every = 50
[fluid]
gas_calibration_steps = 0  # the builder's count (test_gas_count_calibration checks it)
[[load]]
type = "pressure"
schedule = "ramp"
a_start = 25.0
a_end = 35.0
t_start = 0.0
t_end = 0.02
"""


@pytest.fixture(scope="module")
def coupled():
    from dpdjax.runner import Job

    system, x, v = build_system(parse_config(CONFIG))
    job = Job(system)
    return job, job.start(x, v)


@pytest.mark.slow
def test_restart_is_bit_identical(coupled, tmp_path):
    """float64: 100 steps in one go == 50 steps, checkpoint, restore, 50 steps.

    The pressure ramp changes a_ww at every step, so the restart must also replay the
    protocol from the step alone.
    """
    job, state0 = coupled
    straight = job.advance(state0, 100)
    first = job.advance(state0, 50)
    path = io.write_checkpoint(tmp_path / "c.ckpt.h5", job, first.state)
    state = job.restore(io.read_checkpoint(path))
    resumed = job.advance(state, 50)
    assert straight.state.positions.dtype == jnp.float64
    for field in ("positions", "velocities", "forces", "displacement"):
        a = np.asarray(getattr(straight.state.md, field))
        b = np.asarray(getattr(resumed.state.md, field))
        assert np.array_equal(a, b), field
    assert int(resumed.state.step) == 100


@pytest.mark.slow
def test_multiple_time_step_restart_is_bit_identical(tmp_path):
    """The same with the impulse scheme (dt 1e-3, 10 substeps): the checkpoint carries the
    inner force (velocity-dependent and stochastic, so not recomputable), and a
    checkpoint of one integrator is refused by the other."""
    from dpdjax.runner import Job

    text = CONFIG.replace("\ndt = 1e-4\n", "\ndt = 1e-3\nsubsteps = 10\n")
    system, x, v = build_system(parse_config(text))
    job = Job(system)
    state0 = job.start(x, v)
    straight = job.advance(state0, 100)
    first = job.advance(state0, 50)
    path = io.write_checkpoint(tmp_path / "m.ckpt.h5", job, first.state)
    saved = io.read_checkpoint(path)
    assert saved["fast_forces"].shape == saved["forces"].shape
    resumed = job.advance(job.restore(saved), 50)
    for field in ("positions", "velocities", "forces", "fast_forces", "displacement"):
        a = np.asarray(getattr(straight.state.md, field))
        b = np.asarray(getattr(resumed.state.md, field))
        assert np.array_equal(a, b), field
    single, _, _ = build_system(parse_config(CONFIG))
    with pytest.raises(ValueError, match="restart: the checkpoint was written with substeps"):
        Job(single).restore(saved)


@pytest.mark.slow
def test_trajectory_file_and_xdmf(coupled, tmp_path):
    job, state = coupled
    out = tmp_path / "t.h5"
    with io.TrajectoryWriter(out, job) as writer:
        writer.write_frame(job, state)
        result = job.advance(state, 100, writer=writer)
    assert result.reason == "done"
    data = io.read_trajectory(out)
    n, nv = job.system.n_beads, job.system.n_vertices
    assert data["frames/positions"].shape == (3, n, 3)
    assert data["frames/shell_positions"].shape == (3, nv, 3)
    assert data["mesh/triangles"].shape == (job.system.shell.mesh.n_triangles, 3)
    assert np.array_equal(data["particles/species"], job.system.species)
    assert len(data["observables/volume"]) == 4          # every 25 steps
    # a_ww is set per step: the force of step 100 uses a_ww(t = 0.01) = 25 + 10 / 2
    assert data["observables/a_ww"][-1] == pytest.approx(30.0, abs=1e-9)
    assert list(data["leaks/gas_outside"]) == [0, 0]
    assert "shell = \"emb\"" in data["attrs"]["config"]
    xdmf = io.write_xdmf(out)
    text = xdmf.read_text()
    assert text.count('TopologyType="Triangle"') == 3 and "t.h5:/frames/positions" in text
    assert "3 samples" not in io.summarize(out) and "frames" in io.summarize(out)
    with pytest.raises(io.OutputError, match="--force"):
        io.TrajectoryWriter(out, job)


@pytest.mark.slow
def test_blowup_names_beads_and_step(coupled):
    job, state = coupled
    velocities = state.velocities.at[500].set(jnp.array([3.0e4, 0.0, 0.0]))
    kicked = dataclasses.replace(state, md=dataclasses.replace(state.md,
                                                               velocities=velocities))
    result = job.advance(kicked, 50)
    assert result.reason == "blowup"
    assert "step 1" in result.message and "500 (" in result.message
    assert int(result.state.step) == int(state.step)      # the last good state


@pytest.mark.slow
def test_checkpoint_refuses_bad_state(coupled, tmp_path):
    job, state = coupled
    positions = state.positions.at[0, 0].set(jnp.nan)
    bad = dataclasses.replace(state, md=dataclasses.replace(state.md, positions=positions))
    with pytest.raises(ValueError, match="non-finite"):
        io.write_checkpoint(tmp_path / "x.h5", job, bad)
    assert not (tmp_path / "x.h5").exists()


def test_cli_errors_write_nothing(tmp_path, capsys):
    from dpdjax.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text(CONFIG.replace("level = 3", "level = 3\nradius = -4.0"))
    out = tmp_path / "never.h5"
    assert main(["run", str(bad), "--out", str(out)]) == 2
    assert "shell.radius" in capsys.readouterr().err
    assert not out.exists()
    good = tmp_path / "good.toml"
    good.write_text(CONFIG)
    out.write_bytes(b"precious")
    assert main(["run", str(good), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
    assert out.read_bytes() == b"precious"
    assert main(["info", str(tmp_path / "missing.h5")]) == 2
    with h5py.File(tmp_path / "other.h5", "w"):
        pass
    assert main(["info", str(tmp_path / "other.h5")]) == 2


@pytest.mark.slow
def test_cli_restart_continues_the_trajectory(tmp_path):
    """`dpdjax run --restart` into the same --out appends to the trajectory, cut back to
    the checkpoint's step, and the continued file equals an uninterrupted run's (float64,
    exact restart: the observables compare bit for bit, wall time excepted)."""
    import shutil

    from dpdjax.cli import main

    config = tmp_path / "c.toml"
    config.write_text(CONFIG)
    straight, piece = tmp_path / "straight.h5", tmp_path / "piece.h5"
    assert main(["run", str(config), "--steps", "150", "--out", str(straight), "--quiet"]) == 0
    assert main(["run", str(config), "--steps", "50", "--out", str(piece), "--quiet"]) == 0
    saved = tmp_path / "at50.ckpt.h5"
    shutil.copy(tmp_path / "piece.ckpt.h5", saved)
    with h5py.File(piece, "r+") as f:        # rows a crashed run wrote past its checkpoint
        for name in f["observables"]:
            d = f["observables"][name]
            d.resize(d.shape[0] + 1, axis=0)
            d[-1] = 75 if name == "step" else -1
    assert main(["run", str(config), "--steps", "100", "--out", str(piece), "--restart",
                 str(saved), "--quiet"]) == 0
    a, b = io.read_trajectory(straight), io.read_trajectory(piece)
    assert list(b["observables/step"]) == list(a["observables/step"]) == [25 * k for k in
                                                                          range(1, 7)]
    for name in a:
        if name.startswith("observables/") and name != "observables/wall_time":
            assert np.array_equal(a[name], b[name]), name
    assert list(b["frames/step"]) == [0, 50, 100, 150]
    assert np.array_equal(a["frames/positions"][-1], b["frames/positions"][-1])
    other = tmp_path / "other.toml"
    other.write_text(CONFIG.replace("seed = 3", "seed = 4"))
    assert main(["run", str(other), "--steps", "50", "--out", str(piece), "--restart",
                 str(saved), "--quiet"]) == 2          # a checkpoint of another system
