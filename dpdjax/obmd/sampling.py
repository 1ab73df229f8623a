"""Sampling of an open run (inside the chunk) and its host observables.

`sample` records per-x-bin sums over the active beads (count, mass, momentum, kinetic
and pair-virial tensor components), the region counts and the boundary's counters;
the pressure tensor is the integrator's momentum flux (below);
`observables` turns a chunk's samples into profiles and time series on the host:
density, flow velocity, temperature and pressure tensor per bin, and the region of
interest's means (what `dpdjax.runner.Job` writes for an open system).

Which pressure. The buffers impose a momentum flux, and the momentum that S81-S84
carries is ``m u = m v + dt/2 f`` (S81 moves a bead by ``dt u``), its pair forces act at
the predicted velocities ``v~ = v - dt/2 f / m`` (S82 with lambda = 1/2). So the
pressure sampled here is ``sum m u u + sum r F(v~)`` per volume: what the momentum
balance of an open region sets equal to p_xx. The usual virial at the state velocities
(``sum m v v + sum r F(v)``, `dpdjax.observables.pressure_tensor`) differs from it by
O(Gamma dt): measured in a periodic box at rho = 3, a = 25, dt = 0.01, 23.47 against
24.71 for gamma = 21.54, k = 1/4 (Gamma dt = 1.1; the kinetic part 3.01 against 3.72),
and within 0.1 of each other at gamma = 4.5, k = 1. (With lambda != 1/2 the pair forces
are taken at ``v``.)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax import sampling as _sampling
from dpdjax.dpd import forces as _forces

from .core import active, buffer_totals, open_slots

if TYPE_CHECKING:
    from dpdjax.simulate import Params, Simulator, State

__all__ = ["sample", "observables"]


def sample(sim: Simulator, params: Params, state: State) -> dict[str, jax.Array]:
    """The open run's raw observables: per-x-bin sums over the active beads of the
    inserted species (water; pairs of two such beads in the virial), the region counts
    and the boundary's counters.

    Returns:
      dict with ``bin_count [bins]``, ``bin_mass [bins]``, ``bin_momentum [bins, 3]``,
      ``bin_kinetic [bins, 4]`` (``sum m v_a v_b`` for xx, yy, zz, xy: the temperature),
      ``bin_transport [bins, 4]`` and ``bin_transport_momentum [bins, 3]`` (``sum m u_a
      u_b``, ``sum m u``: the kinetic momentum flux), ``bin_virial [bins, 4]`` (``sum
      r_a F_b`` of the pairs at ``v~``, half to each bead's bin), ``region_count [3]`` (left buffer, region of interest, right buffer,
      beads of the inserted species), ``buffer_load [2, 3]`` (the total loads of the
      step), ``inserted``, ``deleted``, ``failed``, ``clipped`` (``[2]`` cumulative);
      with a shell also ``shell``: the dict of `dpdjax.sampling.shell_sample` (volume,
      area, wall pressures: the pair terms at ``v~``, as the virial's).
    """
    boundary = sim.boundary
    md = state.md
    x, v = md.positions, md.velocities
    n, dtype = x.shape[0], x.dtype
    dpd = sim.dpd_at(params, md.step)
    masses = sim.masses(dpd, n).astype(dtype)
    box = jnp.asarray(sim.box, dtype)
    # the profiles are the inserted species' (water): a shell's vertices and its gas
    # sit in some bins with forces the pair virial does not see (the membrane's)
    fluid = active(boundary, x) & open_slots(sim, n)
    bins = boundary.bins
    width = boundary.length / bins
    b = jnp.clip(jnp.floor(x[:, 0] / width).astype(jnp.int32), 0, bins - 1)
    b = jnp.where(fluid, b, bins)                        # parked: the dropped bin

    def per_bin(values):
        return jax.ops.segment_sum(values, b, bins + 1)[:bins]

    m = jnp.where(fluid, masses, 0.0)
    pairs_of = ((0, 0), (1, 1), (2, 2), (0, 1))
    kinetic = jnp.stack([m * v[:, a] * v[:, c] for a, c in pairs_of], axis=1)
    half = 0.5 * jnp.asarray(params.dt, dtype) * md.forces / masses[:, None]
    u = v + half                                    # S81's transport velocity
    transport = jnp.stack([m * u[:, a] * u[:, c] for a, c in pairs_of], axis=1)
    predicted = v - half if sim.lam == 0.5 else v   # the velocities of the step's force
    terms = _forces.pair_terms(x, predicted, sim.species, state.pairs.idx, dpd, box,
                               md.seed, md.step, jnp.asarray(params.dt, dtype), sim.noise)
    live = jnp.concatenate([fluid, jnp.zeros(1, bool)])
    keep = terms.mask & live[terms.i] & live[terms.j]
    f = terms.force_vectors(jnp.where(keep, terms.total(), 0.0))
    sep = terms.separation
    w = 0.5 * jnp.stack([sep[:, a] * f[:, c] for a, c in pairs_of], axis=1)      # [P, 4]
    b_pad = jnp.concatenate([b, jnp.full(1, bins, jnp.int32)])
    virial = (jax.ops.segment_sum(w, b_pad[terms.i], bins + 1)
              + jax.ops.segment_sum(w, b_pad[terms.j], bins + 1))[:bins]
    xb, L = boundary.buffer, boundary.length
    region = jnp.stack([jnp.sum(fluid & (x[:, 0] < xb)),
                        jnp.sum(fluid & (x[:, 0] >= xb) & (x[:, 0] < L - xb)),
                        jnp.sum(fluid & (x[:, 0] >= L - xb))]).astype(jnp.int32)
    ostate = state.open
    out = {
        "bin_count": per_bin(fluid.astype(jnp.int32)),
        "bin_mass": per_bin(m),
        "bin_momentum": per_bin(m[:, None] * v),
        "bin_kinetic": per_bin(kinetic),
        "bin_transport": per_bin(transport),
        "bin_transport_momentum": per_bin(m[:, None] * u),
        "bin_virial": virial,
        "region_count": region,
        "buffer_load": buffer_totals(params.boundary, ostate.momentum, box[1] * box[2],
                                      md.step * jnp.asarray(params.dt, dtype),
                                      jnp.asarray(params.dt, dtype)),
        "inserted": ostate.inserted, "deleted": ostate.deleted, "failed": ostate.failed,
        "clipped": ostate.clipped,
    }
    if sim.shell is not None:                 # volume, area, wall pressures, ...
        out["shell"] = _sampling.shell_sample(sim, params, x, terms)
    return out


def observables(boundary, samples: dict, kT_dof: float = 3.0, area: float = 1.0) -> dict:
    """Host time series and profiles of a chunk's `sample` output.

    Args:
      boundary: the `OpenBoundary`.
      samples: numpy ``{key: [n, ...]}`` stacked samples (a ``shell`` dict is left to
        the caller, `dpdjax.runner.Job.observables`).
      kT_dof: degrees of freedom per bead of the temperature (3).
      area: the cross-section ``A = L_y L_z``.

    Returns:
      ``{key: [n]}`` series: ``count_left``, ``count_roi``, ``count_right``,
      ``n_active``, ``density_roi``, ``temperature`` (region of interest, velocities
      relative to each bin's mean flow), ``pressure_xx``, ``pressure_water`` (``tr P /
      3``), ``stress_xy`` (``P_xy``; all three the momentum flux of the module docstring,
      over the region of interest), the
      cumulative ``inserted_*``, ``deleted_*``, ``failed_*``, ``clipped_*`` (left, right),
      ``load_{left,right}_{x,y}``; and ``profile_*`` ``[n, bins]``: ``density``,
      ``velocity_x``, ``velocity_y``, ``temperature``, ``pressure_xx``, ``stress_xy``.
    """
    s = {k: np.asarray(v, float) for k, v in samples.items() if k != "shell"}
    bins = boundary.bins
    width = boundary.length / bins
    volume = width * area
    count = s["bin_count"]
    mass = s["bin_mass"]
    safe = np.where(mass > 0, mass, 1.0)
    velocity = s["bin_momentum"] / safe[..., None]                        # [n, bins, 3]
    transport_velocity = s["bin_transport_momentum"] / safe[..., None]
    kinetic = s["bin_kinetic"].copy()                                     # xx yy zz xy
    transport = s["bin_transport"].copy()
    flow = [(0, 0), (1, 1), (2, 2), (0, 1)]
    for c, (a, b) in enumerate(flow):                   # peculiar: minus the bin's flow
        kinetic[..., c] -= mass * velocity[..., a] * velocity[..., b]
        transport[..., c] -= mass * transport_velocity[..., a] * transport_velocity[..., b]
    pressure = (transport + s["bin_virial"]) / volume
    centres = (np.arange(bins) + 0.5) * width
    roi = (centres > boundary.buffer) & (centres < boundary.length - boundary.buffer)
    n_roi = count[:, roi].sum(1)
    out = {
        "count_left": s["region_count"][:, 0], "count_roi": s["region_count"][:, 1],
        "count_right": s["region_count"][:, 2], "n_active": count.sum(1),
        "density_roi": n_roi / (volume * roi.sum()),
        "temperature": kinetic[:, roi, :3].sum((1, 2)) / (kT_dof * np.maximum(n_roi, 1)),
        "pressure_xx": pressure[:, roi, 0].mean(1),
        "pressure_water": pressure[:, roi, :3].sum(2).mean(1) / 3.0,
        "stress_xy": pressure[:, roi, 3].mean(1),
    }
    for k, side in enumerate(("left", "right")):
        for name in ("inserted", "deleted", "failed", "clipped"):
            out[f"{name}_{side}"] = s[name][:, k]
        for a, axis in enumerate("xy"):
            out[f"load_{side}_{axis}"] = s["buffer_load"][:, k, a]
    temperature = kinetic[..., :3].sum(-1) / (kT_dof * np.maximum(count, 1))
    out.update(profile_density=count / volume, profile_velocity_x=velocity[..., 0],
               profile_velocity_y=velocity[..., 1], profile_temperature=temperature,
               profile_pressure_xx=pressure[..., 0], profile_stress_xy=pressure[..., 3])
    return out
