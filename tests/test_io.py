"""Output, checkpoints, exact restart, blow-up reports and the run/info commands."""

import dataclasses

import h5py
import jax.numpy as jnp
import numpy as np
import pytest

from dpdjax import io
from dpdjax.config import parse_config
from dpdjax.system import build_system

# The coupled system of configs/small_emb.toml (Table S3 shell on a level-2 icosphere
# of radius 2 r_c, gas inside, water outside, 934 beads, float64), with the sampling
# and chunk length of tests/test_simulate.py's driver (10 steps each): the same
# compiled init, chunk and step programs serve these tests, tests/test_run_errors.py and
# tests/test_simulate.py (XLA compilation, not stepping, is most of their time). The
# ramp spans 80 steps, so that a_ww changes at every step of every run below.
CONFIG = """
[system]
shell = "emb"
box = [7.0, 7.0, 7.0]
seed = 1
[shell]
radius = 2.0
level = 2
[run]
steps = 80
dt = 1e-4
equilibrate_steps = 0      # lattice start: these tests check the builder, not the start
chunk_steps = 10
sample_every = 10
frame_every = 20
checkpoint_every = 20
leak_every = 20
[fluid]
gas_calibration_steps = 0  # the builder's count (test_gas_count_calibration checks it)
[[load]]
type = "pressure"
schedule = "ramp"
a_start = 25.0
a_end = 35.0
t_start = 0.0
t_end = 0.008
"""


@pytest.fixture(scope="module")
def coupled():
    from dpdjax.runner import Job

    system, x, v = build_system(parse_config(CONFIG))
    job = Job(system)
    return job, job.start(x, v)


@pytest.mark.slow
def test_restart_is_bit_identical(coupled, tmp_path):
    """float64: 40 steps in one go == 20 steps, checkpoint, restore, 20 steps.

    The pressure ramp changes a_ww at every step, so the restart must also replay the
    protocol from the step alone; the neighbor list is rebuilt in the resumed steps (the
    light gas, m = 1.3e-3, moves ~5e-3 r_c a step), so the restored list and
    displacement are used. Exactness needs no longer run. The restored list has the
    saved list's buffer sizes (the same compiled chunk, not one sized anew).
    """
    from dpdjax.dpd.neighbors import capacity_of

    job, state0 = coupled
    straight = job.advance(state0, 40)
    first = job.advance(state0, 20)
    path = io.write_checkpoint(tmp_path / "c.ckpt.h5", job, first.state)
    state = job.restore(io.read_checkpoint(path))
    assert capacity_of(state.pairs) == capacity_of(first.state.pairs)
    rebuilds = job.driver.stats.rebuilds
    resumed = job.advance(state, 20)
    assert job.driver.stats.rebuilds > rebuilds
    assert straight.state.positions.dtype == jnp.float64
    for field in ("positions", "velocities", "forces", "displacement"):
        a = np.asarray(getattr(straight.state.md, field))
        b = np.asarray(getattr(resumed.state.md, field))
        assert np.array_equal(a, b), field
    assert int(resumed.state.step) == 40


@pytest.mark.slow
def test_multiple_time_step_restart_is_bit_identical(coupled, tmp_path):
    """The same with the impulse scheme (dt 1e-3, 10 substeps): the checkpoint carries the
    inner force (velocity-dependent and stochastic, so not recomputable), and a
    checkpoint of one integrator is refused by the other (the single-step system of
    that refusal is the `coupled` fixture's)."""
    from dpdjax.runner import Job

    text = CONFIG.replace("\ndt = 1e-4\n", "\ndt = 1e-3\nsubsteps = 10\n")
    system, x, v = build_system(parse_config(text))
    job = Job(system)
    state0 = job.start(x, v)
    straight = job.advance(state0, 40)
    first = job.advance(state0, 20)
    path = io.write_checkpoint(tmp_path / "m.ckpt.h5", job, first.state)
    saved = io.read_checkpoint(path)
    assert saved["fast_forces"].shape == saved["forces"].shape
    rebuilds = job.driver.stats.rebuilds
    resumed = job.advance(job.restore(saved), 20)
    assert job.driver.stats.rebuilds > rebuilds
    for field in ("positions", "velocities", "forces", "fast_forces", "displacement"):
        a = np.asarray(getattr(straight.state.md, field))
        b = np.asarray(getattr(resumed.state.md, field))
        assert np.array_equal(a, b), field
    single, _ = coupled
    with pytest.raises(ValueError, match="restart: the checkpoint was written with substeps"):
        single.restore(saved)


@pytest.mark.slow
def test_trajectory_file_and_xdmf(coupled, tmp_path):
    job, state = coupled
    out = tmp_path / "t.h5"
    with io.TrajectoryWriter(out, job) as writer:
        writer.write_frame(job, state)
        result = job.advance(state, 40, writer=writer)
    assert result.reason == "done"
    data = io.read_trajectory(out)
    n, nv = job.system.n_beads, job.system.n_vertices
    assert data["frames/positions"].shape == (3, n, 3)
    assert data["frames/shell_positions"].shape == (3, nv, 3)
    assert data["mesh/triangles"].shape == (job.system.shell.mesh.n_triangles, 3)
    assert np.array_equal(data["particles/species"], job.system.species)
    assert len(data["observables/volume"]) == 4          # every 10 steps
    # a_ww is set per step: the force of step 40 uses a_ww(t = 0.004) = 25 + 10 / 2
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
    result = job.advance(kicked, 20)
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
    bad.write_text(CONFIG.replace("radius = 2.0", "radius = -4.0"))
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
    assert main(["run", str(config), "--steps", "60", "--out", str(straight), "--quiet"]) == 0
    assert main(["run", str(config), "--steps", "20", "--out", str(piece), "--quiet"]) == 0
    saved = tmp_path / "at20.ckpt.h5"
    shutil.copy(tmp_path / "piece.ckpt.h5", saved)
    with h5py.File(piece, "r+") as f:        # rows a crashed run wrote past its checkpoint
        for name in f["observables"]:
            d = f["observables"][name]
            d.resize(d.shape[0] + 1, axis=0)
            d[-1] = 30 if name == "step" else -1
    assert main(["run", str(config), "--steps", "40", "--out", str(piece), "--restart",
                 str(saved), "--quiet"]) == 0
    a, b = io.read_trajectory(straight), io.read_trajectory(piece)
    assert list(b["observables/step"]) == list(a["observables/step"]) == [10 * k for k in
                                                                          range(1, 7)]
    for name in a:
        if name.startswith("observables/") and name != "observables/wall_time":
            assert np.array_equal(a[name], b[name]), name
    assert list(b["frames/step"]) == [0, 20, 40, 60]
    assert np.array_equal(a["frames/positions"][-1], b["frames/positions"][-1])
    other = tmp_path / "other.toml"
    other.write_text(CONFIG.replace("seed = 1", "seed = 2"))
    assert main(["run", str(other), "--steps", "20", "--out", str(piece), "--restart",
                 str(saved), "--quiet"]) == 2          # a checkpoint of another system
