"""Observables of a shell in a DPD fluid: pure functions of the state arrays.

* Shape: `enclosed_volume` / `surface_area` (from `dpdjax.geometry`), `diameters` along
  and across an axis (the extents of the vertex projections, S65 for the EMB,
  D and H for the GV).
* `winding_number`: the point-in-closed-mesh test. The winding number of a closed
  surface about a point is the sum of the signed solid angles of its triangles over
  4 pi (Van Oosterom & Strackee, IEEE Trans. Biomed. Eng. 30, 125, 1983, for the solid
  angle of a triangle): +-1 inside, 0 outside, to round-off, for any closed mesh,
  convex or not, whatever its orientation. Vectorised over points x triangles in
  batches (`jax.lax.map`), so memory stays bounded.
* `count_leaks`: gas beads outside and water beads inside the shell. Only the water beads
  inside the shell's padded bounding box are tested, through a fixed-capacity index
  list (shapes stay static under jit); the capacity is checked and reported.
* `region_virial`: the pair virial split between the gas and the water, each pair's
  ``r_ij . F_ij`` shared half and half between its two beads (the Irving-Kirkwood split;
  shell beads' halves are not counted): divided by the region's volume, the mean
  virial pressure of the region. The conservative part is returned per species pair
  *without* ``a_ab``, so that a protocol that changes ``a_ww`` along the run (S4.4)
  turns it into a pressure on the host with the current table. For the gas this mean
  includes the depletion layer at the wall (the gas does not fill the shell volume up
  to the vertices), so it is below the bulk gas pressure.
* `wall_pressures`: the pressure each fluid exerts on the shell, measured mechanically:
  the fluid's pair forces on the vertices projected on the vertex normals, per area.
  This is the load the membrane feels (``p_out - p_in`` of S66, S71).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from dpdjax.geometry import enclosed_volume, minimum_image, surface_area, vertex_area_vectors

__all__ = [
    "enclosed_volume",
    "surface_area",
    "diameters",
    "triangle_solid_angles",
    "winding_number",
    "count_leaks",
    "region_virial",
    "vertex_area_vectors",
    "wall_pressures",
    "WINDING_BATCH",
]

# Points per batch of the winding-number test: 64 points x 5,120 triangles x 9 floats of
# float64 is ~24 MB of intermediates, small against the fluid's neighbor list.
WINDING_BATCH = 64


def diameters(positions: jax.Array, axis: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Extent of the shell along ``axis`` and across it.

    Args:
      positions: ``[n, 3]`` unwrapped vertex positions.
      axis: ``[3]`` direction (normalised here).

    Returns:
      ``(along, across)``: ``max - min`` of the projections on ``axis``, and the mean of
      the same extent along two directions perpendicular to it.
    """
    axis = axis / jnp.linalg.norm(axis)
    helper = jnp.where(jnp.abs(axis[0]) < 0.9, jnp.array([1.0, 0.0, 0.0], axis.dtype),
                       jnp.array([0.0, 1.0, 0.0], axis.dtype))
    e1 = jnp.cross(axis, helper)
    e1 = e1 / jnp.linalg.norm(e1)
    e2 = jnp.cross(axis, e1)

    def extent(direction):
        p = positions @ direction
        return jnp.max(p) - jnp.min(p)

    return extent(axis), 0.5 * (extent(e1) + extent(e2))


def triangle_solid_angles(point: jax.Array, corners: jax.Array) -> jax.Array:
    """``[t]`` signed solid angles of triangles ``corners [t, 3, 3]`` seen from ``point``."""
    a, b, c = (corners[:, k] - point for k in range(3))
    la, lb, lc = (jnp.linalg.norm(v, axis=-1) for v in (a, b, c))
    numerator = jnp.sum(a * jnp.cross(b, c), axis=-1)
    denominator = (la * lb * lc + jnp.sum(a * b, -1) * lc + jnp.sum(a * c, -1) * lb
                   + jnp.sum(b * c, -1) * la)
    return 2.0 * jnp.arctan2(numerator, denominator)


def winding_number(points: jax.Array, vertices: jax.Array, triangles: jax.Array,
                   batch_size: int = WINDING_BATCH) -> jax.Array:
    """``[p]`` winding number of the closed mesh about each point.

    Args:
      points: ``[p, 3]`` in the same (unwrapped) frame as ``vertices``.
      vertices: ``[n, 3]`` mesh vertices.
      triangles: ``[t, 3]`` int triangles.
      batch_size: points per batch.

    Returns:
      ``[p]``: +-1 inside (the sign is the orientation's: -1 for the SI's inward
      normals), 0 outside; a point on the surface gives +-1/2.
    """
    corners = vertices[triangles]

    def one(point):
        return jnp.sum(triangle_solid_angles(point, corners)) / (4.0 * jnp.pi)

    return jax.lax.map(one, points, batch_size=batch_size)


def count_leaks(positions: jax.Array, species: jax.Array, vertices: jax.Array,
                triangles: jax.Array, box: jax.Array, gas_index: jax.Array,
                water_id: int, capacity: int, padding: float = 1.0) -> dict:
    """Beads on the wrong side of the shell.

    Args:
      positions: ``[N, 3]`` wrapped bead positions.
      species: ``[N]`` species ids.
      vertices: ``[n, 3]`` unwrapped shell vertices.
      triangles: ``[t, 3]``.
      box: ``[3]``.
      gas_index: ``[G]`` static indices of the gas beads (all tested).
      water_id: species id of water.
      capacity: how many water beads inside the padded bounding box can be tested.
      padding: bounding-box padding (r_c).

    Returns:
      dict with ``gas_outside``, ``water_inside`` (int counts), ``water_candidates``
      (water beads found in the box; more than ``capacity`` means the water count is
      incomplete) and ``leaked`` (``[N]`` bool: the beads counted).
    """
    centre = 0.5 * (jnp.max(vertices, 0) + jnp.min(vertices, 0))
    low = jnp.min(vertices, 0) - centre - padding
    high = jnp.max(vertices, 0) - centre + padding
    relative = minimum_image(positions - centre, box) + centre
    gas_points = relative[gas_index]
    gas_inside = jnp.abs(winding_number(gas_points, vertices, triangles)) > 0.5
    local = relative - centre
    in_box = jnp.all((local > low) & (local < high), axis=-1) & (species == water_id)
    n = positions.shape[0]
    (candidates,) = jnp.nonzero(in_box, size=capacity, fill_value=n)
    points = relative.at[candidates].get(mode="fill", fill_value=0.0)
    # padded slots are placed far outside: their winding number is 0
    points = jnp.where((candidates < n)[:, None], points, centre + 2.0 * (high - low))
    water_in = (jnp.abs(winding_number(points, vertices, triangles)) > 0.5) & (candidates < n)
    leaked = jnp.zeros(n, bool).at[gas_index].set(~gas_inside)
    leaked = leaked.at[candidates].max(water_in, mode="drop")
    return {"gas_outside": jnp.sum(~gas_inside), "water_inside": jnp.sum(water_in),
            "water_candidates": jnp.sum(in_box), "leaked": leaked}


def region_virial(terms, positions, velocities, species, params, region,
                  n_regions: int) -> dict:
    """Pair virial and kinetic sums per region (inside the shell, outside, ...).

    Args:
      terms: `dpdjax.dpd.forces.PairTerms` of the step (from ``pair_terms``).
      positions, velocities: ``[N, 3]``.
      species: ``[N]`` species ids.
      params: the `DPDParameters` (masses, cutoff).
      region: ``[N]`` int region of every bead, ``-1`` for beads not counted (shell).
      n_regions: number of regions R.

    Returns:
      dict of ``unit_conservative [R, S, S]`` (sum over pairs of type (a <= b) of
      ``w r`` with ``w = 1 - r/r_c``: times ``a_ab`` it is the conservative
      ``sum r . F``), ``dissipative_random [R]`` (``sum r . F`` of the other two forces)
      and ``kinetic [R]`` (``sum m v^2``).
    """
    s = params.n_species
    r = jnp.where(terms.mask, 1.0 / terms.inverse_distance, 0.0)
    unit = jnp.where(terms.mask, (1.0 - r / params.cutoff) * r, 0.0)
    other = (terms.dissipative + terms.random) * r
    ri = region.at[terms.i].get(mode="fill", fill_value=-1)
    rj = region.at[terms.j].get(mode="fill", fill_value=-1)
    si = species.at[terms.i].get(mode="clip")
    sj = species.at[terms.j].get(mode="clip")
    pair_type = jnp.minimum(si, sj) * s + jnp.maximum(si, sj)
    unit_c = jnp.zeros((n_regions, s * s), positions.dtype)
    dr = jnp.zeros((n_regions,), positions.dtype)
    for rr in (ri, rj):
        ok = rr >= 0
        idx = jnp.where(ok, rr, 0)
        unit_c = unit_c.at[idx, pair_type].add(jnp.where(ok, 0.5 * unit, 0.0))
        dr = dr.at[idx].add(jnp.where(ok, 0.5 * other, 0.0))
    masses = params.mass.astype(positions.dtype)[species]
    kinetic_per_bead = masses * jnp.sum(velocities * velocities, axis=-1)
    ok = region >= 0
    kinetic = jnp.zeros((n_regions,), positions.dtype).at[jnp.where(ok, region, 0)].add(
        jnp.where(ok, kinetic_per_bead, 0.0))
    return {"unit_conservative": unit_c.reshape(n_regions, s, s),
            "dissipative_random": dr, "kinetic": kinetic}


def wall_pressures(terms, species, vertices, triangles, n_species: int,
                   magnitude: jax.Array | None = None) -> jax.Array:
    """``[S]`` normal force per area that each species exerts on the shell, inward > 0.

    The shell vertices must be beads ``0 .. n-1`` (so that in each listed pair ``i < j``
    a shell-fluid pair has the vertex as ``i``). The force of species s on vertex v,
    projected on the vertex's inward unit normal, summed over vertices and divided by
    the area: for water outside it is the pressure on the shell from outside, for gas
    inside minus the pressure from inside. Instantaneous; the dissipative and random
    parts average out. ``magnitude`` (``[P]``): the pair force magnitudes to use instead
    of the total, e.g. ``terms.conservative``: the contact pressure without the random
    force's white noise (std 85 against 0.16 per sample for a 162-vertex shell at dt =
    1e-4). It leaves out the mean normal friction (dissipative + random: 1.4 of 30.2 in
    the EMB wave run of docs/obmd.md) and, in a flow, the dissipative normal stress,
    which shifts the phase of a sound wave's pressure on the wall (0.3 rad at f = 0.2
    there). The dissipative and random parts are not separately unbiased: sampled at
    the step that drew them, the random force is correlated with the velocities.
    """
    n = vertices.shape[0]
    contact = terms.mask & (terms.i < n) & (terms.j >= n)
    force = jnp.where(contact[:, None], terms.force_vectors(magnitude), 0.0)
    sj = species.at[terms.j].get(mode="clip")
    on_vertex = jnp.zeros((n_species, n, 3), vertices.dtype).at[sj, terms.i].add(
        force, mode="drop")
    normals = vertex_area_vectors(vertices, triangles)
    norm = jnp.linalg.norm(normals, axis=-1)
    unit = normals / norm[:, None]
    return jnp.einsum("svk,vk->s", on_vertex, unit) / jnp.sum(norm)
