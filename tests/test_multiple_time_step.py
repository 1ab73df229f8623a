"""The impulse (r-RESPA) multiple-time-step scheme of `dpdjax.simulate` (issue 14):
the shell's own force at dt / n inside each DPD step.

Same small coupled system as tests/test_simulate.py (Table S3 shell on a level-2
icosphere of radius 2 r_c, gas inside, water outside, 934 beads, float64). What is
validated here: the scheme's algebra (n = 1 is S81-S84), energy conservation without
the thermostat at a ten times longer outer step, exact chunking and checkpoint restart,
the stability bound (`dpdjax.step_bounds`) and the config. The coupled-run validation
(temperatures per species, volume fluctuations, S71 slope, GV E_l, leaks over long
runs, speed) is in experiments/multiple_time_step.py, bench_multiple_time_step.py and
dynamic_mechanics.py --integrator.
"""


import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dpdjax import membrane as mb
from dpdjax.config import ConfigError, parse_config
from dpdjax.driver import Driver
from dpdjax.runner import build
from dpdjax.simulate import Simulator
from dpdjax.system import build_system
from test_simulate import SMALL


@pytest.fixture(scope="module")
def nve():
    jax.config.update("jax_enable_x64", True)
    system, x, v = build_system(parse_config(SMALL))
    return system, x, v


def _hamiltonian(params):
    """No thermostat (gamma = 0 for every pair, hence sigma = 0) and no load (the ramp
    held at its start: a_ww = 25 at every step): a Hamiltonian system. Set as values of
    the leaves, so that the simulators below are those of `dpdjax.runner.build` for
    configs/small_emb.toml (tests/test_io.py's and tests/test_simulate.py's: XLA
    compilation, not stepping, is most of these tests' time, and they share it)."""
    dpd = dataclasses.replace(params.dpd, dissipative=jnp.zeros_like(params.dpd.dissipative))
    pressure = dataclasses.replace(params.pressure, a_end=params.pressure.a_start)
    return params.replace(dpd=dpd, pressure=pressure)


def _with_substeps(system, n):
    """`build`'s simulator with ``run.substeps = n`` (coupled samples every 10 steps)
    and the Hamiltonian parameters."""
    config = system.config.replace_run(substeps=n)
    sim, params = build(dataclasses.replace(system, config=config), sample_every=10)
    return sim, _hamiltonian(params)


@pytest.fixture(scope="module")
def drivers(nve):
    """``drivers(n, chunk_steps=10) -> (driver, params)`` for the Hamiltonian system
    with n substeps, one `Driver` per (n, chunk length) for the module: the tests below
    share their compiled inits and chunks."""
    system, _, _ = nve
    sims, made = {}, {}

    def get(n, chunk_steps=10):
        if n not in sims:
            sims[n] = _with_substeps(system, n)
        sim, params = sims[n]
        if (n, chunk_steps) not in made:
            made[(n, chunk_steps)] = Driver(sim, chunk_steps)
        return made[(n, chunk_steps)], params

    return get


def _with_dt(params, dt):
    """``params`` with the step ``dt`` (same dtype, not weakly typed: the same compiled
    chunk for every dt)."""
    return params.replace(dt=jnp.asarray(dt, params.dt.dtype))


_ENERGY = {}


def _energy_fn(sim):
    """``sim.energy`` jitted once per simulator."""
    if id(sim) not in _ENERGY:
        _ENERGY[id(sim)] = (sim, jax.jit(sim.energy))
    return _ENERGY[id(sim)][1]


@pytest.mark.slow
def test_one_substep_is_the_single_step_scheme(nve, drivers):
    """With n = 1 the impulse step (slow and fast groups evaluated apart, the fast force
    carried in the state) is S81-S84 at lambda = 1/2 (each force sees the half-kicked
    velocity, S82's predictor; the noise keys coincide): 20 steps (two chunks of 10,
    with list rebuilds: the light gas, m = 1.3e-3, moves ~5e-3 r_c a step) agree to
    round-off (1e-12 relative; the two differ only in the order of the same additions).
    The single-step driver is the one the energy test uses (one compilation for both)."""
    system, x, v = nve
    single, params = drivers(1)
    impulse = Driver(Simulator(**{**single.sim._arguments,
                                  "fast_species": ("shell", "gas")}), 10)
    assert impulse.sim.n_fast == system.n_vertices + len(system.gas_index)
    out = []
    for driver in (single, impulse):
        rebuilds = driver.stats.rebuilds
        state, _ = driver.run(params, driver.init(params, x, v, seed=1), 20)
        assert driver.stats.rebuilds > rebuilds
        out.append(state)
    assert out[0].md.fast_forces is None and out[1].md.fast_forces is not None
    np.testing.assert_allclose(out[1].velocities, out[0].velocities, rtol=0, atol=1e-10)
    np.testing.assert_allclose(out[1].positions, out[0].positions, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_ten_substeps_conserve_energy_at_ten_times_the_step(nve, drivers):
    """Without a thermostat the total energy of shell + gas + water, over 0.05 tau:
    the outer step 1e-3 with 10 substeps keeps it as well as the single step at 1e-4
    (within 2x of its largest excursion; measured over 0.2 tau: 1.23e-2 vs 1.23e-2 per
    bead, both set by the inner step 1e-4: experiments/multiple_time_step.py --nve), and
    2 substeps at 1e-4 better than 1 (the stiff shell, omega dt = 0.66 at
    1e-4, dominates the single step's error)."""
    system, x, v = nve
    excursion = {}
    for dt, n in ((1e-4, 1), (1e-4, 2), (1e-3, 10)):
        driver, params = drivers(n)
        params = _with_dt(params, dt)
        state = driver.init(params, x, v, seed=1)
        energy = _energy_fn(driver.sim)
        e0 = float(energy(params, state))
        worst = 0.0
        for _ in range(int(round(0.05 / dt)) // 10):
            state, _ = driver.run(params, state, 10)
            worst = max(worst, abs(float(energy(params, state)) - e0))
        excursion[(dt, n)] = worst / x.shape[0]
    assert excursion[(1e-3, 10)] < 2.0 * excursion[(1e-4, 1)], excursion
    assert excursion[(1e-4, 2)] < excursion[(1e-4, 1)], excursion


@pytest.mark.slow
def test_chunks_of_the_impulse_scheme_join_exactly(nve, drivers):
    """A run cut into chunks equals one chunk bit for bit (the state carries the total
    force; the slow part is recovered the same way after a cut, a checkpoint or a
    replay). 10 substeps at dt = 1e-3: one chunk of 20 steps against two of 10 (the
    energy test's and tests/test_io.py's chunk), with list rebuilds inside (the gas
    moves ~0.05 r_c a step; exactness needs no longer run)."""
    system, x, v = nve
    whole, params = drivers(10, 20)
    cut, _ = drivers(10)
    params = _with_dt(params, 1e-3)
    chunks = cut.stats.chunks
    a, _ = whole.run(params, whole.init(params, x, v, seed=3), 20)
    b, _ = cut.run(params, cut.init(params, x, v, seed=3), 20)
    assert cut.stats.chunks - chunks == 2 and whole.stats.rebuilds > 0
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    np.testing.assert_array_equal(a.md.fast_forces, b.md.fast_forces)


def test_substeps_config():
    water = '[system]\nshell = "none"\nbox = [6.0, 6.0, 6.0]\n[run]\nsteps = 100\ndt = 0.01\n'
    with pytest.raises(ConfigError, match="run.substeps: 2 without a shell"):
        parse_config(water + "substeps = 2\n")
    with pytest.raises(ConfigError, match="run.substeps"):
        parse_config(water + "substeps = 0\n")
    config = parse_config(SMALL.replace("\ndt = 1e-4\n", "\ndt = 1e-3\nsubsteps = 10\n"))
    assert config.run.substeps == 10


@pytest.mark.slow
def test_bounds_against_dense_eigenvalues_and_a_two_bead_friction(nve, drivers):
    """The shell's omega_max by Lanczos on Hessian-vector products equals the dense
    eigenvalue of M^-1/2 H M^-1/2 (162 vertices) to 1e-6 (the Lanczos tolerance is
    1e-4 on a well separated top eigenvalue: measured agreement ~1e-10); and for two
    beads at distance r the friction rate is gamma w^(2k) (1/m_i + 1/m_j) exactly."""
    from dpdjax import step_bounds as sb

    system, x, v = nve
    driver, params = drivers(1)
    sim = driver.sim
    state = driver.init(params, x, v, seed=1)
    vertices = sim.shell_vertices(state.md.positions)
    mass = np.asarray(params.dpd.mass)[system.species[: sim.n_vertices]]

    def energy(y):
        return mb.membrane_energy(y, params.reference, params.membrane, sim.shell.model)

    # jitted: half the time of the op-by-op Hessian
    hessian = np.asarray(jax.jit(jax.hessian(energy))(vertices)).reshape(vertices.size, -1)
    scale = np.repeat(1.0 / np.sqrt(mass), 3)
    dense = np.sqrt(np.linalg.eigvalsh(scale[:, None] * hessian * scale[None, :])[-1])
    lanczos = sb._omega_shell(sim, params, vertices, mass)
    assert abs(lanczos / dense - 1) < 1e-6, (lanczos, dense)

    # the thermostatted tables (the Hamiltonian ones have gamma = 0: no friction to check)
    dpd = build(system, sample_every=10)[1].dpd
    assert float(np.asarray(dpd.dissipative)[dpd.index("shell"), dpd.index("water")]) > 0
    pair = np.array([[0], [1]])
    two = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0]])
    species = np.array([dpd.index("shell"), dpd.index("water")])
    m = np.asarray(dpd.mass)[species]
    friction, stiffness = sb._largest_pair_rates(two, species, pair, dpd, np.full(3, 10.0),
                                                 m, np.ones(1, bool))
    gamma = float(np.asarray(dpd.dissipative)[species[0], species[1]])
    k = float(dpd.pair_kernel_powers()[species[0], species[1]])
    a = float(np.asarray(dpd.conservative)[species[0], species[1]])
    inv = 1 / m[0] + 1 / m[1]
    assert friction == pytest.approx(gamma * 0.4 ** (2 * k) * inv, rel=1e-12)
    assert stiffness == pytest.approx(np.sqrt(a / dpd.cutoff * inv), rel=1e-12)


@pytest.mark.slow
def test_a_step_above_the_bound_is_refused_in_one_line(tmp_path, capsys):
    """`dpdjax run` at 20x the Table S2 step (level-2 shell: omega_max 6.6e3 / tau, so
    omega dt = 13) stops before the first step with exit 2 and one line that names the
    bound and a number of substeps that meets it; with those substeps it starts."""
    from dpdjax.cli import main

    text = SMALL.replace("\ndt = 1e-4\n", "\ndt = 2e-3\n").replace(
        'path = "out/small_emb.h5"', f'path = "{tmp_path / "e.h5"}"')
    assert "dt = 2e-3" in text and str(tmp_path) in text
    config = tmp_path / "e.toml"
    config.write_text(text)
    assert main(["run", str(config), "--quiet", "--steps", "100"]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert lines[0].startswith("error: run.dt: 0.002 with 1 substep(s) exceeds the "
                               "stability bound (shell omega_max 6.6"), lines[0]
    assert "allowed: run.dt / run.substeps <= 0.000301" in lines[0], lines[0]
    system, x, v = build_system(parse_config(text.replace("\ndt = 2e-3\n",
                                                          "\ndt = 2e-3\nsubsteps = 10\n")))
    from dpdjax.runner import Job

    job = Job(system)
    job.start(x, v)
    assert job.bounds.inner > 2e-4 and job.bounds.outer > 2e-3
