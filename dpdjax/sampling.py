"""What a chunk of `dpdjax.simulate.Simulator` samples: the fluid observables (SI S4) or
the coupled run's raw observables (shell in DPD water), pure functions of a `State`.

`Simulator.sample_fn` picks one by its ``sample`` setting (`dpdjax.simulate.SAMPLES`);
both are jit- and vmap-able and run inside the chunk's ``lax.scan``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from dpdjax import geometry, observables
from dpdjax import membrane as mb
from dpdjax import shell_observables as so
from dpdjax.dpd import forces as _forces

if TYPE_CHECKING:
    from dpdjax.simulate import Params, Simulator, State

__all__ = ["fluid_sample", "coupled_sample", "shell_sample"]


def fluid_sample(sim: Simulator, params: Params, state: State) -> dict[str, jax.Array]:
    """Fluid observables: temperature, pressure parts, momentum, MSD.

    Returns:
      dict with ``temperature []``, ``pressure_kinetic``, ``pressure_conservative``,
      ``pressure_dissipative``, ``pressure_random`` (``[]`` each, ``tr(P) / 3``),
      ``pressure_tensor [3, 3]`` (total), ``momentum [3]``, ``msd []``.
    """
    md = state.md
    dtype = md.positions.dtype
    dpd = sim.dpd_at(params, md.step)
    masses = sim.masses(dpd, md.positions.shape[0]).astype(dtype)
    terms = _forces.pair_terms(md.positions, md.velocities, sim.species, state.pairs.idx,
                               dpd, sim.box, md.seed, md.step,
                               jnp.asarray(params.dt, dtype), sim.noise)
    tensor = observables.pressure_tensor(terms, md.velocities, masses, sim.box)
    out = {f"pressure_{k}": observables.scalar_pressure(v)
           for k, v in tensor._asdict().items()}
    out.update(
        temperature=observables.kinetic_temperature(md.velocities, masses),
        pressure_tensor=tensor.total,
        momentum=observables.total_momentum(md.velocities, masses),
        msd=observables.mean_squared_displacement(md.displacement),
    )
    return out


def coupled_sample(sim: Simulator, params: Params, state: State) -> dict[str, jax.Array]:
    """The coupled run's raw observables (turned into pressures and temperatures on
    the host by `dpdjax.runner.Job.observables`): the region-resolved virial, the
    ``a_ab`` table of the step, per-species kinetic sums, the largest move the coming
    step will make, and the shell's volume, area, wall pressures, diameters, elastic
    and bending energies and the loads' observables."""
    md = state.md
    x, v = md.positions, md.velocities
    dtype = x.dtype
    dpd = sim.dpd_at(params, md.step)
    dt = jnp.asarray(params.dt, dtype)
    masses = sim.masses(dpd, x.shape[0]).astype(dtype)
    box = jnp.asarray(sim.box, dtype)
    terms = _forces.pair_terms(x, v, sim.species, state.pairs.idx, dpd, box, md.seed,
                               md.step, dt, sim.noise)
    out = so.region_virial(terms, x, v, sim.species, dpd, sim.region, 2)
    out["conservative"] = dpd.conservative          # the virial is recorded without it
    kinetic = masses * jnp.sum(v * v, axis=-1)
    out["kinetic_species"] = jnp.zeros(sim.n_species, dtype).at[sim.species].add(kinetic)
    step_move = dt * v + (0.5 * dt * dt) * md.forces / masses[:, None]
    out["max_step_displacement"] = jnp.max(jnp.linalg.norm(step_move, axis=-1))
    if sim.shell is not None:
        out.update(shell_sample(sim, params, x, terms))
    return out


def shell_sample(sim: Simulator, params: Params, x: jax.Array, terms) -> dict[str, jax.Array]:
    """The shell's raw observables at positions ``x``: ``volume``, ``area``,
    ``wall_pressure [species]`` (`dpdjax.shell_observables.wall_pressures` of the pair
    ``terms``) and ``wall_pressure_conservative`` (of their conservative part only),
    ``diameter_along``, ``diameter_across``, ``energy_elastic``,
    ``energy_bending`` and the loads' observables (a periodic or an open run)."""
    vertices = sim.shell_vertices(x)
    ref = params.reference
    out = {"volume": geometry.enclosed_volume(vertices, ref.triangles),
           "wall_pressure": so.wall_pressures(terms, sim.species, vertices, ref.triangles,
                                              sim.n_species),
           "wall_pressure_conservative": so.wall_pressures(
               terms, sim.species, vertices, ref.triangles, sim.n_species,
               terms.conservative),
           "area": geometry.surface_area(vertices, ref.triangles)}
    if ref.axis_vertices is not None:
        bottom, top = ref.axis_vertices
        axis = vertices[top] - vertices[bottom]
    else:
        axis = jnp.asarray(sim.shell.axis, x.dtype)
    out["diameter_along"], out["diameter_across"] = so.diameters(vertices, axis)
    energies = mb.energy_terms(vertices, ref, params.membrane, sim.shell.model)
    zero = jnp.zeros((), x.dtype)
    out["energy_elastic"] = energies.get("lim", zero) + energies.get("orthotropic", zero)
    out["energy_bending"] = energies.get("kantor", zero)
    for load in params.loads:
        out.update(load.observe(vertices))
    return out
