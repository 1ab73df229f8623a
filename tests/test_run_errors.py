"""Blow-ups, re-allocation limits and restart totals of `dpdjax run` (issue 15, items 2
and 5): each case ends with its documented exit code and one ``error:`` line, within
seconds, with readable output files."""

import time

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dpdjax.cli import main
from dpdjax.dpd import random_fluid, water_parameters
from dpdjax.driver import ChunkBlowUp, Driver
from dpdjax.simulate import Params, Simulator

from test_io import CONFIG as SMALL_EMB

# equilibrate_steps = 0: the lattice start (the 400-step fluid relaxation before the run,
# which these tests do not check, was most of their time: its own compilations)
WATER = """
[system]
shell = "none"
box = [5.0, 5.0, 5.0]
[run]
steps = 200
dt = {dt}
stability_check = false
equilibrate_steps = 0
chunk_steps = 50
sample_every = 25
frame_every = 50
checkpoint_every = 50
leak_every = 50
[output]
path = "{out}"
"""

# The coupled system of tests/test_io.py's CONFIG (configs/small_emb.toml's level-2 shell
# of radius 2 r_c, gas, water, 934 beads; its chunking, sampling and ramp): the same
# compiled programs (init, chunk, the one-step replay that names the beads) serve both
# files. The ramp plays no part in the blow-up.
def _small_emb(dt: float, out) -> str:
    assert "\ndt = 1e-4\n" in SMALL_EMB
    return (SMALL_EMB.replace("\ndt = 1e-4\n", f"\ndt = {dt}\nstability_check = false\n")
            + f'[output]\npath = "{out}"\n')


def _error_lines(err: str):
    return [line for line in err.splitlines() if line.strip()]


@pytest.mark.slow
def test_water_blowup_before_the_first_sample_exits_3_with_output(tmp_path, capsys):
    # dt = 0.5 is 50x the stable DPD step: the first chunk explodes. The run must say so
    # (exit 3, one error line naming the step range), not crash in the plot (issue 15:
    # KeyError 'time', exit 1), and leave a readable trajectory and a plot
    out = tmp_path / "w.h5"
    config = tmp_path / "w.toml"
    config.write_text(WATER.format(dt=0.5, out=out))
    assert main(["run", str(config), "--quiet"]) == 3
    lines = _error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and lines[0].startswith("error: blow-up at step"), lines
    with h5py.File(out, "r") as f:
        assert "step" not in f["observables"]            # no sample was taken
        assert list(f["frames/step"][()]) == [0]         # the start frame
    assert main(["info", str(out)]) == 0                 # and `info` reads it
    assert (tmp_path / "w.png").stat().st_size > 0


@pytest.mark.parametrize("dt", [0.05, 2e-3])
@pytest.mark.slow
def test_shell_blowup_at_large_dt_is_reported_not_reallocated(tmp_path, capsys, dt):
    # the EMB at 500x and 20x the Table S2 dt: the stiff shell explodes, the exploding
    # beads overflow the neighbor list; the run must report the blow-up (exit 3) instead
    # of re-allocating and replaying for minutes (issue 15: 450-500 s, memory growing).
    # 120 s bounds build + compile + the replay that names the beads on this machine
    out = tmp_path / "e.h5"
    config = tmp_path / "e.toml"
    config.write_text(_small_emb(dt, out))
    t0 = time.perf_counter()
    assert main(["run", str(config), "--quiet"]) == 3
    assert time.perf_counter() - t0 < 120
    lines = _error_lines(capsys.readouterr().err)
    assert len(lines) == 1 and lines[0].startswith("error: blow-up at step"), lines
    assert "beads" in lines[0]


def test_chunk_blowup_is_raised_before_any_reallocation():
    # a bead kicked to 1e4 r_c / tau moves 100 r_c in the first step: ChunkBlowUp at the
    # chunk's start step, and the list is never re-allocated for the exploded state
    params = water_parameters()
    box = np.full(3, 5.0)
    driver = Driver(Simulator(params, box), chunk_steps=20, max_step_displacement=1.0)
    p = Params(dpd=params, dt=0.01)
    x, v = random_fluid(jax.random.key(0), 375, box, params, dtype=jnp.float64)
    state = driver.init(p, x, v.at[7].set(jnp.array([1e4, 0.0, 0.0])), seed=1)
    with pytest.raises(ChunkBlowUp, match="moved") as err:
        driver.run(p, state, 40)
    assert err.value.step == 0
    assert driver.stats.reallocations == 0


@pytest.mark.slow
def test_reallocation_has_a_physical_ceiling():
    # extra capacity of 200 pair slots per bead is > 8x the 13.8 neighbours a bead has
    # within r_c + skin = 1.3 at rho = 3: refused with a one-line reason
    params = water_parameters()
    box = np.full(3, 5.0)
    driver = Driver(Simulator(params, box))
    x, v = random_fluid(jax.random.key(0), 375, box, params, dtype=jnp.float64)
    state = driver.init(Params(dpd=params, dt=0.01), x, v, seed=1)
    driver.reallocate(state, 64)             # within the ceiling
    with pytest.raises(ValueError, match="neighbor list: re-allocation"):
        driver.reallocate(state, 200)


@pytest.mark.slow
def test_restart_runs_up_to_the_total_steps(tmp_path, capsys):
    # run.steps is the total: 100 steps (--steps), then a restart without --steps runs
    # the remaining 100 and ends at step 200; a second restart has nothing to do
    out = tmp_path / "r.h5"
    config = tmp_path / "r.toml"
    config.write_text(WATER.format(dt=0.01, out=out))
    assert main(["run", str(config), "--steps", "100", "--quiet"]) == 0
    ckpt = tmp_path / "r.ckpt.h5"
    assert main(["run", str(config), "--restart", str(ckpt), "--quiet"]) == 0
    with h5py.File(ckpt, "r") as f:
        assert int(f.attrs["step"]) == 200
    with h5py.File(out, "r") as f:
        assert list(f["observables/step"][()]) == [25 * k for k in range(1, 9)]
    capsys.readouterr()
    assert main(["run", str(config), "--restart", str(ckpt), "--quiet"]) == 0
    assert "nothing to do" in capsys.readouterr().out


@pytest.mark.slow
def test_ctrl_c_while_stepping_checkpoints_and_the_restart_finishes(tmp_path):
    # A real SIGINT to a running `dpdjax run` once it reports steps: exit 130 within a
    # few seconds (it stops at the next 50-step chunk, ~0.1 s here), with a checkpoint
    # at a chunk boundary; re-running with --restart and no --steps finishes the job at
    # the config's total run.steps (issue 15: Ctrl-C must stop, and re-running the same
    # command must complete the original run)
    import signal
    import subprocess
    import sys

    out = tmp_path / "c.h5"
    config = tmp_path / "c.toml"
    config.write_text(WATER.format(dt=0.01, out=out).replace("steps = 200", "steps = 200000"))
    cli = "import sys; from dpdjax.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen([sys.executable, "-c", cli, "run", str(config)],
                            stderr=subprocess.PIPE, text=True)
    for line in proc.stderr:                 # the build stages, then the progress lines
        if line.startswith("step "):
            break
    sent = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    rest = proc.communicate(timeout=60)[1]
    assert proc.returncode == 130, rest
    assert time.perf_counter() - sent < 10
    ckpt = tmp_path / "c.ckpt.h5"
    with h5py.File(ckpt, "r") as f:
        step = int(f.attrs["step"])
    assert 0 < step < 200000 and step % 50 == 0
    # finish: a shorter total, so that the test stays short (the checkpoint is of the
    # same system; only [run] differs)
    config.write_text(WATER.format(dt=0.01, out=out).replace("steps = 200", f"steps = {step + 100}"))
    assert main(["run", str(config), "--restart", str(ckpt), "--quiet"]) == 0
    with h5py.File(ckpt, "r") as f:
        assert int(f.attrs["step"]) == step + 100
