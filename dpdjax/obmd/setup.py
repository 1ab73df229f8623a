"""An open system from a config (``[boundary] type = "obmd"``): the periodic box, the
static `OpenBoundary`, the `BoundaryParams`, and the start's fluid (buffers at
alpha_B of the bulk density, spare slots parked)."""

from __future__ import annotations

import math

import numpy as np

from dpdjax.config.boundary import GAP

from .core import BoundaryParams, OpenBoundary

__all__ = ["periodic_box", "open_boundary", "boundary_params", "open_fluid", "spare_slots",
           "CANDIDATE_SLACK"]

# USHER's candidate slots over the beads expected within r_c of the two buffers at the
# bulk density (a denser fluid overflows, grows and replays: nothing is lost).
CANDIDATE_SLACK = 1.5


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
    length, ly, lz = (float(v) for v in config.system.box)
    rho = config.fluid.water_density
    expected = 2 * rho * (b.buffer + params.cutoff) * ly * lz
    return OpenBoundary(length=length, buffer=b.buffer, gap=GAP,
                        species=params.index("water"), cutoff=params.cutoff,
                        blend=b.blend, control_every=b.control_every,
                        max_inserts=b.max_inserts,
                        candidate_capacity=int(math.ceil(CANDIDATE_SLACK * expected)) + 64,
                        usher_iterations=b.usher_iterations, bins=b.bins)


def boundary_params(config) -> BoundaryParams | None:
    """The `BoundaryParams` of a config (floats; the caller casts to the run dtype)."""
    b = config.boundary
    if not b.is_open:
        return None
    ly, lz = (float(v) for v in config.system.box[1:])
    return BoundaryParams(
        p_xx=b.p_xx, p_yx=b.p_yx, wave_amplitude=b.wave_amplitude,
        wave_frequency=b.wave_frequency, alpha=b.alpha,
        tau=b.relaxation_steps * config.run.dt,
        n0=config.fluid.water_density * b.buffer * ly * lz,
        usher_energy=b.usher_energy, usher_step=b.usher_step)


def open_fluid(config, water: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The start's water of an open system: only the open region ``0 <= x < L``, and in
    the buffers a random alpha_B of it (the mass control's target, so that the start
    does not first drain the buffers: a piston-like transient of the whole region)."""
    b = config.boundary
    length = float(config.system.box[0])
    x = water[:, 0]
    water = water[(x >= 0) & (x < length)]
    x = water[:, 0]
    in_buffer = (x < b.buffer) | (x >= length - b.buffer)
    keep = ~in_buffer | (rng.uniform(size=len(water)) < b.alpha)
    return water[keep]


def spare_slots(config, n_beads: int) -> int:
    """Parked slots to add to a start of ``n_beads`` beads (``boundary.spare_slots``)."""
    return int(math.ceil(config.boundary.spare_slots * n_beads))
