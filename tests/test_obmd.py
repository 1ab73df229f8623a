"""The open boundary (`dpdjax.obmd`): parked slots, buffer loads, momentum bookkeeping,
USHER insertion, replay; and (slow) open water at rest."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dpdjax import obmd, simulate
from dpdjax.dpd import cell_list
from dpdjax.dpd import species as sp

RHO = 3.0


def open_water(length=12.0, buffer=3.0, side=5.0, spare_slots=None, p_xx=23.62, p_yx=0.0,
               wave=(0.0, 0.0), control_every=1, dtype=jnp.float64, seed=0, sample=None,
               sample_every=1, dt=0.01, buffer_fill=0.5, arrays=False):
    """A small open box of DPD water, the buffers filled to ``buffer_fill`` of the bulk
    density (below alpha_B: insertions start at once), with ``spare_slots`` parked slots
    (default 15 % of the bulk count): ``(sim, params, state)``, or ``(sim, params,
    positions, velocities)`` with ``arrays``."""
    dpd = sp.water_parameters()
    n_bulk = int(RHO * length * side * side)
    x, v = sp.random_fluid(jax.random.key(seed), n_bulk, np.array([length, side, side]),
                           dpd, dtype=dtype)
    x, v = np.array(x), np.array(v)
    in_buffer = (x[:, 0] < buffer) | (x[:, 0] >= length - buffer)
    keep = ~(in_buffer & (np.random.default_rng(seed).uniform(size=n_bulk) > buffer_fill))
    spare = int(0.15 * n_bulk) if spare_slots is None else int(spare_slots)
    boundary = obmd.OpenBoundary(length=length, buffer=buffer, gap=2.0, species=0,
                                 control_every=control_every, max_inserts=16,
                                 bins=int(length))
    x = np.concatenate([x[keep], np.zeros((spare, 3))])
    v = np.concatenate([v[keep], np.zeros((spare, 3))])
    x[-spare:, 0] = boundary.park_x
    n = len(x)
    sim = simulate.Simulator(dpd, [length + 2.0, side, side],
                             species=np.zeros(n, np.int32), boundary=boundary,
                             sample=sample, sample_every=sample_every)
    f = lambda value: jnp.asarray(value, dtype)
    bp = obmd.BoundaryParams(p_xx=f(p_xx), p_yx=f(p_yx), wave_amplitude=f(wave[0]),
                             wave_frequency=f(wave[1]), wave_phase=f(0.0), alpha=f(0.6),
                             tau=f(10 * dt),
                             n0=f(RHO * buffer * side * side),
                             usher_energy=f(obmd.usher_target_energy(0.6 * RHO, 25.0)),
                             usher_step=f(1.0))
    params = simulate.Params(dpd=simulate.cast_params(dpd, dtype), dt=f(dt), boundary=bp)
    if arrays:
        return sim, params, jnp.asarray(x, dtype), jnp.asarray(v, dtype)
    pairs = sim.allocate(jnp.asarray(x, dtype), extra_capacity=2)
    state = sim.init_fn(params, jnp.asarray(x, dtype), jnp.asarray(v, dtype), pairs,
                        seed=seed + 1)
    return sim, params, state


def pair_set(idx, n):
    idx = np.asarray(idx)
    keep = idx[0] < n
    return set(map(tuple, idx[:, keep].T.tolist()))


@pytest.mark.slow
def test_parked_slots_are_in_no_pair_and_do_not_trigger_rebuilds():
    """The cell list with ``open_x`` lists exactly the pairs of the active beads (the
    same set as a list built without the parked ones), and parking a bead is not a move
    of the half-skin rule. Exact set comparisons."""
    rng = np.random.default_rng(3)
    box = np.array([10.0, 6.0, 6.0])
    n = 600
    x = rng.uniform(0, 1, (n, 3)) * np.array([8.0, 6.0, 6.0])
    parked = rng.uniform(size=n) < 0.2
    x[parked, 0] = 9.0
    fns = cell_list.neighbor_list_fns(box, 1.0, 0.3, open_x=8.0)
    nbrs = fns.allocate(jnp.asarray(x))
    closed = cell_list.neighbor_list_fns(box, 1.0, 0.3)
    active = np.flatnonzero(~parked)
    ref = closed.allocate(jnp.asarray(x[active]))
    expected = {tuple(sorted((int(active[i]), int(active[j]))))
                for i, j in pair_set(ref.idx, active.size)}
    assert pair_set(nbrs.idx, n) == expected
    assert not bool(nbrs.did_buffer_overflow)
    # park one more active bead far from its reference position: no rebuild
    y = x.copy()
    y[active[0], 0] = 9.0
    _, rebuilt = nbrs.update_fn.and_flag(jnp.asarray(y), nbrs)
    assert not bool(rebuilt)
    # bring a parked bead back into the open region: a rebuild, and it is listed
    z = x.copy()
    back = np.flatnonzero(parked)[0]
    z[back] = [4.0, 3.0, 3.0]
    new, rebuilt = nbrs.update_fn.and_flag(jnp.asarray(z), nbrs)
    assert bool(rebuilt)
    assert any(back in pair for pair in pair_set(new.idx, n))


def test_buffer_loads_sum_to_the_imposed_forces():
    """Each buffer's spread load sums to ``A p_xx e_x -/+ A P_yx e_y`` plus the deleted
    momentum over dt (round-off, float64), and its weight vanishes at the buffer's
    inner face and is 1 beyond the blend zone."""
    boundary = obmd.OpenBoundary(length=20.0, buffer=5.0, gap=2.0, species=0)
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.uniform(0, 1, (2000, 3)) * np.array([20.0, 4.0, 4.0]))
    masses = jnp.asarray(rng.uniform(0.5, 2.0, 2000))
    f = lambda value: jnp.asarray(value, jnp.float64)
    bp = obmd.BoundaryParams(p_xx=f(7.0), p_yx=f(0.3), wave_amplitude=f(2.0),
                             wave_frequency=f(0.05), wave_phase=f(0.4), alpha=f(0.6),
                             tau=f(0.1), n0=f(1.0), usher_energy=f(1.0), usher_step=f(1.0))
    momentum = jnp.asarray([[0.1, -0.2, 0.3], [-0.4, 0.5, 0.6]])
    area, time, dt = 16.0, 3.0, 0.01
    forces = obmd.buffer_forces(boundary, bp, x, masses, momentum, area, f(time), f(dt))
    left = np.asarray(x[:, 0]) < 5.0
    right = np.asarray(x[:, 0]) >= 15.0
    wave = 2.0 * np.sin(2 * np.pi * 0.05 * time + 0.4)
    np.testing.assert_allclose(np.asarray(forces)[left].sum(0),
                               [area * (7.0 + wave), -area * 0.3, 0.0]
                               + np.asarray(momentum[0]) / dt, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(forces)[right].sum(0),
                               [-area * 7.0, area * 0.3, 0.0]
                               + np.asarray(momentum[1]) / dt, rtol=1e-12)
    assert np.all(np.asarray(forces)[~left & ~right] == 0.0)
    probe = jnp.asarray([[5.0 - 1e-9, 0, 0], [5.0 - 0.25 * 5.0 - 1e-9, 0, 0],
                         [15.0 + 1e-9, 0, 0], [19.0, 0, 0]])
    g = np.asarray(obmd.buffer_weights(boundary, probe))
    np.testing.assert_allclose([g[0, 0], g[0, 1], g[1, 2], g[1, 3]], [0, 1, 0, 1],
                               atol=1e-9)


def half_step_momentum(sim, state, dt=0.01, dpd=None):
    """``sum m v + dt/2 f`` over the active beads (`obmd` docstring: conserved); the
    masses of ``dpd`` (default: all 1)."""
    md = state.md
    act = np.asarray(obmd.active(sim.boundary, md.positions))
    masses = (np.ones(act.sum()) if dpd is None else
              np.asarray(sim.masses(dpd, md.positions.shape[0]))[act])[:, None]
    return ((masses * np.asarray(md.velocities)[act]).sum(0)
            + 0.5 * dt * np.asarray(md.forces)[act].sum(0))


@pytest.mark.slow
@pytest.mark.parametrize("wave", [(0.0, 0.0), (3.0, 0.2)])
def test_momentum_of_deleted_beads_is_returned_to_the_buffers(wave):
    """Pair forces cancel, a deleted bead's half-step momentum is handed back to its
    buffer and a new bead enters at rest, so ``H = sum m v + dt/2 f`` of the active beads
    changes only by the net load, here ``dt A dp sin(2 pi f t)`` per step (the opposite
    normal and shear loads cancel). Over 300 steps with dozens of deletions and insertions:
    equal to round-off (1e-9 of the momentum one deletion carries)."""
    sim, params, state = open_water(p_yx=0.5, wave=wave)
    run = jax.jit(lambda p, s: sim.chunk_fn(p, s, 300))
    h0 = half_step_momentum(sim, state)
    end, report = run(params, state)
    h1 = half_step_momentum(sim, end)
    assert bool(report.finite) and not bool(report.overflow)
    o = end.open
    assert int(o.deleted.sum()) > 15 and int(o.inserted.sum()) > 15
    steps = np.arange(1, 301)
    area = 25.0
    drive = 0.01 * area * wave[0] * np.sin(2 * np.pi * wave[1] * steps * 0.01).sum()
    np.testing.assert_allclose(h1 - h0, [drive, 0.0, 0.0], atol=1e-9)


@pytest.mark.slow
def test_usher_inserts_below_the_target_energy_and_replays_exactly():
    """A control step's insertions end below USHER's target energy, and the same chunk
    from the same state gives the same bits (the insertion randomness is keyed on seed,
    step and index). USHER sums over the beads present before the step's insertions and
    those inserted before it, so the energy against the former alone is a lower bound of
    its accepted energy: below E_t exactly (float64, no tolerance)."""
    sim, params, state = open_water(control_every=5)
    run = jax.jit(lambda p, s: sim.chunk_fn(p, s, 200))
    end, _ = run(params, state)
    again, _ = run(params, state)
    for a, b in zip(jax.tree_util.tree_leaves(end), jax.tree_util.tree_leaves(again)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the beads inserted at the last control step (step 200): parked before it
    before, _ = jax.jit(lambda p, s: sim.chunk_fn(p, s, 199))(params, state)
    length = sim.boundary.length
    x0 = np.asarray(before.md.positions)
    x1 = np.asarray(end.md.positions)
    new = (x0[:, 0] >= length) & (x1[:, 0] < length)
    assert new.sum() > 0
    old = (x1[:, 0] < length) & ~new
    box = np.asarray(sim.box)
    target = float(params.boundary.usher_energy)
    for i in np.flatnonzero(new):
        d = x1[i] - x1[old]
        d -= box * np.round(d / box)
        w = np.clip(1 - np.sqrt((d * d).sum(1)), 0, None)
        assert 0.5 * 25.0 * np.sum(w * w) < target


@pytest.mark.slow
def test_running_out_of_slots_grows_the_system_and_replays_exactly():
    """With 4 spare slots the buffers' insertions run out of slots; the driver grows
    the system (parked slots appended) and replays the chunk. The run equals, bit for
    bit, one that had the grown slot count from the start."""
    from dpdjax.driver import Driver

    sim, params, x, v = open_water(spare_slots=4, arrays=True)
    driver = Driver(sim, chunk_steps=100)
    end, _ = driver.run(params, driver.init(params, x, v, seed=1), 300)
    n = end.positions.shape[0]
    assert n > x.shape[0]                                  # it grew
    sim_b, params_b, x_b, v_b = open_water(spare_slots=4 + n - x.shape[0], arrays=True)
    driver_b = Driver(sim_b, chunk_steps=100)
    end_b, _ = driver_b.run(params_b, driver_b.init(params_b, x_b, v_b, seed=1), 300)
    assert end_b.positions.shape[0] == n                   # it did not
    for name in ("positions", "velocities"):
        np.testing.assert_array_equal(np.asarray(getattr(end, name)),
                                      np.asarray(getattr(end_b, name)))
    np.testing.assert_array_equal(np.asarray(end.open.inserted),
                                  np.asarray(end_b.open.inserted))


OPEN_CONFIG = """
[system]
shell = "none"
box = [12.0, 5.0, 5.0]
[run]
steps = 200
dt = 0.01
sample_every = 10
chunk_steps = 100
[boundary]
type = "obmd"
buffer = 3.0
spare_slots = 0.0
"""


@pytest.mark.parametrize("line, message", [
    ("p_xx = 30.0", "boundary.p_xx: 30 holds the water at a_ww = 25 at rho = 3.41"),
    ("buffer = 7.5", "boundary.buffer: 7.5 leaves no region of interest"),
    ("blend = 1.5", "boundary.blend: 1.5; allowed: 0 < blend <= 1"),
    ("type = 'open'", "boundary.type: 'open'; allowed: 'periodic', 'obmd'"),
])
def test_impossible_boundary_settings_are_refused_in_one_line(line, message):
    from dpdjax.config import ConfigError, parse_config

    text = OPEN_CONFIG.replace('buffer = 3.0', line if line.startswith("buffer")
                               else "buffer = 3.0\n" + line)
    if line.startswith("type"):
        text = text.replace('type = "obmd"\n', "")
    with pytest.raises(ConfigError, match=re.escape(message)):
        parse_config(text)


def test_default_p_xx_is_the_measured_equation_of_state():
    """p_xx defaults to 23.62 at a_ww = 25, rho = 3 (docs/dpd.md: 23.62 +- 0.02), USHER's
    target to pi a alpha rho / 15, and the simulation box is the region plus the gap."""
    import math

    from dpdjax.config import parse_config
    from dpdjax.obmd import setup

    config = parse_config(OPEN_CONFIG)
    assert config.boundary.p_xx == pytest.approx(23.62, rel=1e-12)
    assert config.boundary.usher_energy == pytest.approx(math.pi * 25 * 0.6 * 3 / 15)
    np.testing.assert_array_equal(setup.periodic_box(config), [14.0, 5.0, 5.0])


@pytest.mark.slow
def test_open_run_restart_is_bit_identical_and_grows(tmp_path):
    """100 steps, a checkpoint, 100 more steps equal 100 steps, a restart from that
    checkpoint in a new job, 100 steps: bit for bit (float64), in a run that grew its
    slots (no spare slots at the start) before the checkpoint; the checkpoint carries
    the boundary's counters. Exact, so a small box (12 x 5 x 5) and one chunk each side
    of the restart show it as well as a long run."""
    from dpdjax import io
    from dpdjax.config import parse_config
    from dpdjax.runner import Job
    from dpdjax.system import build_system

    # alpha_B = 1: the buffers start full and ask for more than the deletions free
    system, x, v = build_system(parse_config(OPEN_CONFIG + "alpha = 1.0\n"))
    job = Job(system)
    first = job.advance(job.start(x, v), 100)
    assert first.state.positions.shape[0] > system.n_beads            # it grew
    path = io.write_checkpoint(tmp_path / "open.ckpt.h5", job, first.state)
    straight = job.advance(first.state, 100)
    job_c = Job(system)
    resumed = job_c.advance(job_c.restore(io.read_checkpoint(path)), 100)
    for field in ("positions", "velocities", "forces", "displacement"):
        np.testing.assert_array_equal(np.asarray(getattr(straight.state.md, field)),
                                      np.asarray(getattr(resumed.state.md, field)))
    for field in ("inserted", "deleted", "failed", "momentum"):
        np.testing.assert_array_equal(np.asarray(getattr(straight.state.open, field)),
                                      np.asarray(getattr(resumed.state.open, field)))


def test_open_observables_turn_bin_sums_into_profiles():
    """`obmd.observables` on hand-made bin sums: density = count / bin volume, flow =
    momentum / mass, k_BT from the peculiar kinetic sums, p_xx = (peculiar transport
    kinetic + virial) / volume, region means over the bins inside the region of
    interest. Exact arithmetic (float64 round-off)."""
    boundary = obmd.OpenBoundary(length=4.0, buffer=1.0, gap=2.0, species=0, bins=4)
    area = 2.0                                    # bins of volume 2
    count = np.array([[2, 6, 6, 2]])
    mass = count.astype(float)
    momentum = np.zeros((1, 4, 3))
    momentum[0, :, 1] = [0.0, 3.0, -3.0, 0.0]     # v_y = 0.5, -0.5 in the region
    kinetic = np.zeros((1, 4, 4))
    kinetic[0, :, :3] = 6.0                       # sum m v_a v_a per component
    kinetic[0, 1, 1] += 6 * 0.25                  # plus the flow's m v_y^2
    kinetic[0, 2, 1] += 6 * 0.25
    transport = kinetic.copy()
    virial = np.zeros((1, 4, 4))
    virial[0, :, 0] = 10.0
    samples = {"bin_count": count, "bin_mass": mass, "bin_momentum": momentum,
               "bin_kinetic": kinetic, "bin_transport": transport,
               "bin_transport_momentum": momentum, "bin_virial": virial,
               "region_count": np.array([[2, 12, 2]]),
               "buffer_load": np.zeros((1, 2, 3)), "inserted": np.zeros((1, 2)),
               "deleted": np.zeros((1, 2)), "failed": np.zeros((1, 2)),
               "clipped": np.zeros((1, 2))}
    out = obmd.observables(boundary, samples, area=area)
    np.testing.assert_allclose(out["profile_density"][0], [1.0, 3.0, 3.0, 1.0])
    np.testing.assert_allclose(out["profile_velocity_y"][0], [0.0, 0.5, -0.5, 0.0])
    np.testing.assert_allclose(out["temperature"], [18.0 / 18.0])   # 3 x 6 / (3 x 6)
    np.testing.assert_allclose(out["pressure_xx"], [(6.0 + 10.0) / 2.0])
    np.testing.assert_allclose(out["density_roi"], [3.0])
    np.testing.assert_allclose(out["count_roi"], [12])


OPEN_SHELL = """
[system]
shell = "emb"
box = [14.0, 7.0, 7.0]
seed = 1
[shell]
radius = 2.0
level = 2
[run]
steps = 100
dt = 1e-4
equilibrate_steps = 0
dtype = "float64"
[fluid]
gas_calibration_steps = 0
[boundary]
type = "obmd"
buffer = 3.0
alpha = 1.0
p_yx = 0.5
wave_amplitude = 3.0
wave_frequency = 20.0
"""


@pytest.fixture(scope="module")
def open_shell():
    """`configs/small_emb.toml`'s shell (level 2, radius 2, gas inside) in a 14 x 7 x 7
    open box with 3 r_c buffers, a third of their beads parked (so that alpha_B = 1
    asks for insertions on every control step), P_yx = 0.5 and a wave: ``(system, base
    simulator, params, x, v)``."""
    from dpdjax.config import parse_config
    from dpdjax.runner import build
    from dpdjax.system import build_system

    jax.config.update("jax_enable_x64", True)
    system, x, v = build_system(parse_config(OPEN_SHELL))
    base, params = build(system, sample_every=1)
    x, v = np.array(x), np.array(v)
    water = np.asarray(system.species) == system.species_id("water")
    in_buffer = water & ((x[:, 0] < 3.0) | ((x[:, 0] >= 11.0) & (x[:, 0] < 14.0)))
    thin = in_buffer & (np.random.default_rng(0).uniform(size=len(x)) < 1 / 3)
    x[thin, 0] = base.boundary.park_x
    v[thin] = 0.0
    return system, base, params, x, v


def _open_with_substeps(system, base, params, n, **options):
    return simulate.Simulator(params.dpd, system.box, system.species, shell=base.shell,
                              wall_species=base.wall_species, substeps=n,
                              boundary=base.boundary, neighbor_settings=base.settings,
                              **options)


@pytest.mark.slow
def test_open_impulse_step_with_one_substep_is_the_open_single_step(open_shell):
    """With a shell in the open box, the impulse scheme at n = 1 (shell and gas pairs
    in the fast group, the buffer loads in the slow force) is the open S81-S84 step:
    20 steps with insertions at steps 10 and 20 agree to round-off (1e-10 in v, 1e-12
    in x: the two differ only in the order of the same additions, as in
    tests/test_multiple_time_step.py), with the same beads inserted."""
    system, base, params, x, v = open_shell
    from dpdjax.driver import Driver

    single = _open_with_substeps(system, base, params, 1)
    split = _open_with_substeps(system, base, params, 1, fast_species=("shell", "gas"))
    assert split.impulse and split.n_fast == system.n_vertices + len(system.gas_index)
    out = []
    for sim in (single, split):
        start = Driver(sim, 10).init(params, x, v, seed=1)
        out.append(jax.jit(lambda s, sim=sim: jax.lax.scan(
            lambda c, _: (sim.step_fn(params, c), None), s, None, length=20)[0])(start))
    assert int(out[0].open.inserted.sum()) > 0
    np.testing.assert_array_equal(out[0].open.inserted, out[1].open.inserted)
    np.testing.assert_allclose(out[1].velocities, out[0].velocities, rtol=0, atol=1e-10)
    np.testing.assert_allclose(out[1].positions, out[0].positions, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_open_impulse_steps_return_the_momentum_of_deleted_beads(open_shell):
    """Four substeps at dt = 4e-4: the half-step momentum of the active beads changes
    only by the wave's net load, as in the single step (the fast forces, pairs and the
    membrane's internal force, sum to zero), over 50 steps with insertions: to 1e-9."""
    system, base, params, x, v = open_shell
    from dpdjax.driver import Driver

    dt = 4e-4
    sim = _open_with_substeps(system, base, params, 4)
    p = params.replace(dt=jnp.asarray(dt))
    start = Driver(sim, 10).init(p, x, v, seed=1)
    end = jax.jit(lambda s: jax.lax.scan(lambda c, _: (sim.step_fn(p, c), None), s, None,
                                         length=50)[0])(start)
    assert int(end.open.inserted.sum()) > 0
    steps = np.arange(1, 51)
    area = 49.0
    drive = dt * area * 3.0 * np.sin(2 * np.pi * 20.0 * steps * dt).sum()
    h0 = half_step_momentum(sim, start, dt, params.dpd)
    h1 = half_step_momentum(sim, end, dt, params.dpd)
    np.testing.assert_allclose(h1 - h0, [drive, 0.0, 0.0], atol=1e-9)


def test_open_run_with_a_shell_samples_its_volume_and_wall_pressures(open_shell):
    """An open run with a shell records the shell's series as a periodic run does
    (`sampling.shell_sample`): `obmd.sample` gives the enclosed volume and area of the
    shell's vertices (to round-off) and the wall pressures per species, and
    `Job.observables` turns them into ``volume`` and ``pressure_outside`` (water's) /
    ``pressure_inside`` (minus gas's), and the same of the conservative pair forces
    alone, keeping none of the raw keys. (One instant's total wall pressure is dominated
    by the pairs' random forces, which only a time average removes: this shell read -27
    and +61 at the starts of two runs, so its value is not checked here.)"""
    from dpdjax import geometry
    from dpdjax.driver import Driver
    from dpdjax.runner import Job

    system, base, params, x, v = open_shell
    state = Driver(base, 10).init(params, x, v, seed=1)
    full = jax.jit(lambda s: base.sample_fn(params, s))(state)
    raw = full["shell"]
    vertices = base.shell_vertices(state.md.positions)
    np.testing.assert_allclose(float(raw["volume"]), float(geometry.enclosed_volume(
        vertices, params.reference.triangles)), rtol=1e-12)
    np.testing.assert_allclose(float(raw["area"]), float(geometry.surface_area(
        vertices, params.reference.triangles)), rtol=1e-12)
    samples = jax.tree.map(lambda a: np.asarray(a)[None], full)
    out = Job(system).observables(samples, 0, 0.0)
    assert out["volume"].shape == (1,) and out["volume"][0] == float(raw["volume"])
    water, gas = system.species_id("water"), system.species_id("gas")
    for suffix in ("", "_conservative"):
        wall = np.asarray(raw["wall_pressure" + suffix])
        assert out["pressure_outside" + suffix][0] == wall[water]
        assert out["pressure_inside" + suffix][0] == -wall[gas]
        assert "wall_pressure" + suffix not in out
    # the conservative pairs only repel: both fluids push on the shell (> 0), each
    # below the bulk water's whole pressure scale (23.6 at rho = 3)
    for key in ("pressure_outside_conservative", "pressure_inside_conservative"):
        assert 0.0 < out[key][0] < 60.0, (key, out[key])
    assert "bin_count" not in out
