"""An open system from a config (``[boundary] type = "obmd"``): the periodic box, the
static `OpenBoundary`, the `BoundaryParams`, and the start's fluid (buffers at
alpha_B of the bulk density, spare slots parked)."""

from __future__ import annotations

import math

import numpy as np

from dpdjax.config.boundary import GAP

from .core import BoundaryParams, OpenBoundary

__all__ = ["periodic_box", "open_boundary", "boundary_params", "open_fluid", "spare_slots",
           "usher_cell_capacity", "CANDIDATE_SLACK"]

# USHER's cells (side >= r_c, volume <= ~1.3 r_c^3) hold this many times the beads
# expected at the bulk density (a fuller cell grows the grid and replays: nothing lost).
CANDIDATE_SLACK = 3.0


def usher_cell_capacity(density: float) -> int:
    """Beads per USHER cell: `CANDIDATE_SLACK` x the bulk count of a 1.3 r_c^3 cell."""
    return max(8, int(math.ceil(CANDIDATE_SLACK * density * 1.3)))


def periodic_box(config) -> np.ndarray:
    """``[3]`` the simulation box: ``[system] box``, x lengthened by the gap if open."""
    box = np.asarray(config.system.box, float)
    if config.boundary.is_open:
        box = box + np.array([GAP, 0.0, 0.0])
    return box


def open_boundary(config, params) -> OpenBoundary | None:
    """The `OpenBoundary` of a config (None for a periodic one)."""
    b = config.boundary
    if not b.is_open:
        return None
    length = float(config.system.box[0])
    return OpenBoundary(length=length, buffer=b.buffer, gap=GAP,
                        species=params.index("water"), cutoff=params.cutoff,
                        blend=b.blend, control_every=b.control_every,
                        max_inserts=b.max_inserts,
                        candidate_capacity=usher_cell_capacity(config.fluid.water_density),
                        usher_iterations=b.usher_iterations, bins=b.bins)


def boundary_params(config) -> BoundaryParams | None:
    """The `BoundaryParams` of a config (floats; the caller casts to the run dtype)."""
    b = config.boundary
    if not b.is_open:
        return None
    ly, lz = (float(v) for v in config.system.box[1:])
    return BoundaryParams(
        p_xx=b.p_xx, p_yx=b.p_yx, wave_amplitude=b.wave_amplitude,
        wave_frequency=b.wave_frequency, wave_phase=b.wave_phase, alpha=b.alpha,
        tau=b.relaxation_steps * config.run.dt,
        n0=config.fluid.water_density * b.buffer * ly * lz,
        usher_energy=b.usher_energy, usher_step=b.usher_step)


def open_fluid(config, water: np.ndarray, rng: np.random.Generator,
               thin: bool = True) -> np.ndarray:
    """The start's water of an open system: only the open region ``0 <= x < L``, and in
    the buffers a random alpha_B of it (the mass control's target, so that the start
    does not first drain the buffers: a piston-like transient of the whole region).
    ``thin = False`` keeps the buffers full: a periodic relaxation before the run (a
    shell's, `dpdjax.runner.Job.relax_fluid`) would spread the region's water into thin
    buffers and leave the whole box at ~2/3 of the density."""
    b = config.boundary
    length = float(config.system.box[0])
    x = water[:, 0]
    water = water[(x >= 0) & (x < length)]
    if not thin:
        return water
    x = water[:, 0]
    in_buffer = (x < b.buffer) | (x >= length - b.buffer)
    keep = ~in_buffer | (rng.uniform(size=len(water)) < b.alpha)
    return water[keep]


def spare_slots(config, n_beads: int) -> int:
    """Parked slots to add to a start of ``n_beads`` beads (``boundary.spare_slots``)."""
    return int(math.ceil(config.boundary.spare_slots * n_beads))
