"""The static description of a coupled run and the builder that makes it from a config.

A `System` holds what does not change along a run: the periodic box (Table S2: 25^3
r_c^3 for mechanical runs), the species of every bead, the DPD pair tables, and the
shell (`ShellModel`: reference mesh and geometry, membrane parameters and model, the
spanning tree that unwraps it). `build_system` makes one from a `dpdjax.config.Config`
together with the initial positions and velocities.

Bead layout: the shell vertices first (bead ``k`` is vertex ``k``), then the gas beads,
then the water. Masses (Table S1: the mass unit is the water per bead at number density
3):

* shell vertex: ``rho_s h A / N_v`` (A the reference area, Table S3's rho_s and h);
* gas bead: ``rho_gas / n_gas`` (Table S3's gas mass density over the chosen number
  density);
* water bead: ``3 / n_water`` (1 at the usual density 3, so the mass density is water's
  whatever the number density).

Placement. Fluid beads are put on a simple cubic lattice 15 % denser than the target
and then thinned at random to the target number density, region by region (gas inside
the shell, water outside): a lattice has no close pairs, so the start carries far less
excess potential energy than uniformly random beads (measured: the temperature stays
within a few per cent of k_BT instead of overshooting while a random start relaxes,
which at dt = 1e-4 would take ~10^4 steps). No fluid bead is placed within
``fluid.exclusion`` (default 0.8 r_c) of a shell vertex: for a plane of vertices of area
density n_s the repulsion energy at distance d is ``n_s pi a (1 - d)^3 (1 + 3 d) / 12``,
~100 k_BT at d = 0.5 and ~3 k_BT at d = 0.8 for a_ws = 100 and the level-4 EMB mesh
(n_s = 12.7 / r_c^2), so a closer bead would be kicked hot on the first step. The number
of beads of a region is ``density x allowed volume`` (the volume estimated from the
fraction of lattice sites that are allowed), so the density in the bulk is the target
and the total is a little below ``density x (V_box - V_shell)``. Velocities are Maxwell-Boltzmann at
k_BT with the total momentum removed, except the shell's, drawn at ``SHELL_START_TEMPERATURE
x k_BT``: the shell starts at its stress-free shape (zero elastic energy) and, being
nearly harmonic there, shares its kinetic energy equally with its elastic energy within a
few vibration periods; started at k_BT it settles at ~k_BT / 2 (measured: 0.52 after 100
steps, level-4 EMB) and the weak shell-water friction (water sits at ~0.8 r_c, w_D ~ 0.04)
then takes far longer than a short run to heat it, cooling the water meanwhile.

Unwrapping. DPD positions are wrapped into the box, but the membrane energy and the
enclosed volume need the shell in one piece. The GV (14.3 r_c) is longer than half a
25 r_c box, so the minimum image relative to one vertex is not enough. `dpdjax.geometry.unwrap`
accumulates minimum-image *edge* vectors (every mesh edge is far shorter than half a
box) along a breadth-first spanning tree of the mesh, by pointer doubling: ``ceil(log2
depth)`` vectorised gathers. The image shifts are integers times the box and carry no
gradient, so ``d unwrapped / d wrapped`` is the identity and the autodiff forces are
unchanged.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax import membrane as mb
from dpdjax import mesh as meshlib
from dpdjax.config import Config, ConfigError
from dpdjax.config.boundary import GAP
from dpdjax.dpd.species import DPDParameters, make_parameters
from dpdjax.geometry import SpanningTree, minimum_image, spanning_tree

# build stages (mesh, placement, gas calibration) with their times; `dpdjax run` prints
# them on stderr (a library user opts in with logging.basicConfig(level=logging.INFO))
log = logging.getLogger("dpdjax")

__all__ = [
    "ShellModel",
    "System",
    "build_system",
    "make_shell_mesh",
    "shell_model",
    "LATTICE_OVERFILL",
    "MIN_CROSSING_BARRIER",
    "crossing_barrier",
    "WATER_MASS_DENSITY",
    "SHELL_START_TEMPERATURE",
]

# Lattice density over the target before random thinning: some thinning is needed so the
# lattice does not leave a commensurability gap at the box edge; 15 % keeps the start
# close to a lattice (few close pairs).
LATTICE_OVERFILL = 1.15
# Smallest allowed repulsion barrier (k_BT) that a fluid bead meets when it crosses the
# shell through the centroid of a triangle (the weakest point of the vertex "wall"): the
# three corners' a (1 - d)^2 / 2, lower bound of the true barrier. Measured at a = 100:
# the level-2 EMB mesh (edge 1.6 r_c, barrier 9.3 k_BT) leaked 2 gas beads within 200
# steps; level 3 (58 k_BT) and level 4 (98 k_BT), GV edge 0.8 (36 k_BT) and 0.275 (101
# k_BT) showed none in any run made (see experiments/emb_impermeability.py).
MIN_CROSSING_BARRIER = 20.0
# Start temperature of the shell vertices in units of k_BT (equipartition with the elastic
# energy halves it; see the module docstring).
SHELL_START_TEMPERATURE = 2.0
# Water mass density in model units (Table S1: unit mass per bead at number density 3).
WATER_MASS_DENSITY = 3.0


@dataclasses.dataclass(frozen=True, eq=False)
class ShellModel:
    """A shell: its stress-free mesh and everything its energy needs.

    Attributes:
      kind: ``"emb"`` or ``"gv"``.
      mesh: reference mesh, centred on the origin.
      reference: `dpdjax.membrane.Reference` of ``mesh``.
      params: `dpdjax.membrane.MembraneParams`.
      model: `dpdjax.membrane.MembraneModel`.
      tree: `dpdjax.geometry.SpanningTree` for unwrapping.
      vertex_mass: mass of every vertex bead.
      axis: ``[3]`` axis for the diameters (GV: along the tips; EMB: z or the tweezers').
      centre: where the shell was placed (r_c).
    """

    kind: str
    mesh: meshlib.Mesh
    reference: mb.Reference
    params: mb.MembraneParams
    model: mb.MembraneModel
    tree: SpanningTree
    vertex_mass: float
    axis: np.ndarray
    centre: np.ndarray

    @property
    def n_vertices(self) -> int:
        return self.mesh.n_vertices

    def energy(self, vertices: jax.Array) -> jax.Array:
        """Total membrane energy of unwrapped vertices (S9 or S14, plus S33)."""
        return mb.membrane_energy(vertices, self.reference, self.params, self.model)

    def energy_terms(self, vertices: jax.Array) -> dict:
        return mb.energy_terms(vertices, self.reference, self.params, self.model)


@dataclasses.dataclass(frozen=True, eq=False)
class System:
    """The static part of a coupled run.

    Attributes:
      config: the validated config it was built from.
      box: ``[3]`` box sides.
      species: ``[N]`` int32 species ids (order of ``params.species``).
      params: `DPDParameters` (masses and pair tables).
      shell: the `ShellModel`, or None for pure water.
      dtype: float dtype of the run.
      gas_index: ``[G]`` indices of the gas beads.
      gas_calibration: what `_calibrate_gas_count` measured (empty when it did not run).
    """

    config: Config
    box: np.ndarray
    species: np.ndarray
    params: DPDParameters
    shell: ShellModel | None
    dtype: np.dtype
    gas_index: np.ndarray
    gas_calibration: dict = dataclasses.field(default_factory=dict)

    @property
    def n_beads(self) -> int:
        return len(self.species)

    @property
    def masses(self) -> np.ndarray:
        return np.asarray(self.params.mass)[self.species]

    @property
    def n_vertices(self) -> int:
        return 0 if self.shell is None else self.shell.n_vertices

    def counts(self) -> dict:
        """Number of beads of each species."""
        return {name: int(np.sum(self.species == k)) for k, name in
                enumerate(self.params.species)}

    def species_id(self, name: str) -> int:
        return self.params.index(name)


# ------------------------------------------------------------------ building blocks
def make_shell_mesh(config: Config) -> meshlib.Mesh:
    """The stress-free shell mesh of a config, centred on the origin (host)."""
    kind, shell = config.system.shell, config.shell
    if kind not in ("emb", "gv"):
        raise ConfigError(f"system.shell: {kind!r} has no mesh; allowed: 'emb', 'gv'")
    if shell.mesh_file is not None:
        # read and checked (closed, inward-oriented) once, by the config's validator
        surface = shell.mesh
        return surface.with_vertices(surface.vertices - surface.vertices.mean(0))
    if kind == "emb":
        surface = meshlib.icosphere(shell.radius, shell.level)
    else:
        surface = meshlib.gas_vesicle(shell.diameter, shell.height, shell.cone_height,
                                      edge_length=shell.edge_length)
    meshlib.validate(surface, closed=True)
    return surface


def crossing_barrier(surface: meshlib.Mesh, repulsion: float, cutoff: float = 1.0) -> float:
    """Lowest repulsion energy (k_BT) of a bead at a triangle's centroid, from its corners.

    ``min over triangles of sum_corners a (1 - d/r_c)^2 / 2`` (the DPD conservative
    potential of Eq. 1 with S79); vertices beyond the corners only add to it.
    """
    corners = surface.vertices[surface.triangles]
    d = np.linalg.norm(corners - corners.mean(1, keepdims=True), axis=-1) / cutoff
    energy = 0.5 * repulsion * np.where(d < 1.0, (1.0 - d) ** 2, 0.0)
    return float(energy.sum(1).min())


def _check_impermeable(config: Config, surface: meshlib.Mesh) -> None:
    a = min(config.conservative[("shell", "water")], config.conservative[("gas", "shell")])
    barrier = crossing_barrier(surface, a)
    if barrier < MIN_CROSSING_BARRIER:
        edge = np.linalg.norm(surface.vertices[surface.edges[:, 1]]
                              - surface.vertices[surface.edges[:, 0]], axis=1).max()
        raise ConfigError(
            f"shell: mesh too coarse to keep the fluids apart: a bead crossing a triangle "
            f"meets {barrier:.3g} k_BT (longest edge {edge:.3g} r_c, a_ws/a_gs = {a:g}); "
            f"allowed: a barrier >= {MIN_CROSSING_BARRIER:g} k_BT (a finer mesh: shell.level"
            f" / shell.edge_length, or larger dpd.conservative.water_shell and gas_shell)")


def shell_model(config: Config, surface: meshlib.Mesh | None = None) -> ShellModel:
    """The config's shell on ``surface`` (default: `make_shell_mesh`), without the
    fluid: e.g. for a quasi-static solve of the very shell a run simulates."""
    surface = make_shell_mesh(config) if surface is None else surface
    kind, s = config.system.shell, config.shell
    orthotropic = kind == "gv"
    params = mb.MembraneParams(
        area_modulus=s.area_modulus, shear_modulus=s.shear_modulus,
        longitudinal_shear=s.longitudinal_shear or 0.0,
        anisotropic_stiffness=s.anisotropic_stiffness or 0.0, bending=s.bending,
        bending_anisotropy=s.bending_anisotropy)
    model = mb.MembraneModel(elasticity="orthotropic" if orthotropic else "lim",
                             bending=s.bending > 0 or s.bending_anisotropy > 0,
                             hold_axis=s.hold_axis)
    axis_arg = "tips" if (orthotropic and "tips" in surface.groups) else None
    reference = mb.reference_geometry(surface, axis=axis_arg,
                                      spontaneous_angle=s.spontaneous_angle)
    params = mb.MembraneParams(*(jnp.asarray(float(v)) for v in params))
    vertex_mass = s.mass_density * s.thickness * surface.area() / surface.n_vertices
    axis = np.array([0.0, 0.0, 1.0])
    for load in config.loads:
        if load.type == "tweezers":
            axis = np.asarray(load.axis, float)
    if "tips" in surface.groups:
        bottom, top = surface.groups["tips"]
        axis = surface.vertices[top] - surface.vertices[bottom]
    centre = np.asarray(s.center if s.center is not None
                        else 0.5 * np.asarray(config.system.box), float)
    return ShellModel(kind, surface, reference, params, model, spanning_tree(surface),
                      float(vertex_mass), axis / np.linalg.norm(axis), centre)


def _lattice(box: np.ndarray, density: float) -> np.ndarray:
    """Simple cubic lattice sites filling the box at about ``density`` (host)."""
    counts = np.maximum(1, np.ceil(box * density ** (1.0 / 3.0)).astype(int))
    axes = [(np.arange(c) + 0.5) * (b / c) for c, b in zip(counts, box)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return grid


def _inside(points: np.ndarray, surface: meshlib.Mesh, centre: np.ndarray,
            box: np.ndarray) -> np.ndarray:
    """Host point-in-shell test (winding number) for wrapped ``points``."""
    from dpdjax.shell_observables import winding_number

    local = minimum_image(points - centre, box)
    low, high = surface.vertices.min(0), surface.vertices.max(0)
    candidate = np.all((local > low) & (local < high), axis=1)
    inside = np.zeros(len(points), bool)
    if candidate.any():
        w = winding_number(jnp.asarray(local[candidate]), jnp.asarray(surface.vertices),
                           jnp.asarray(surface.triangles), batch_size=256)
        inside[candidate] = np.abs(np.asarray(w)) > 0.5
    return inside


def _thin(allowed: np.ndarray, density: float, site_volume: float,
          rng: np.random.Generator) -> np.ndarray:
    """A random subset of the ``allowed`` sites at ``density`` (volume = sites x site volume)."""
    target = int(round(density * site_volume * len(allowed)))
    if target > len(allowed):
        raise ConfigError(f"fluid: density {density} is above the placement lattice's "
                          f"{1.0 / site_volume:.3g}; allowed: a lower density")
    chosen = rng.choice(len(allowed), size=target, replace=False)
    return allowed[np.sort(chosen)]


# Gas beads this far from every vertex are "bulk" for the gas-count calibration: beyond the
# exclusion gap (0.8) and the first density layer at the soft wall (~0.3 thick).
GAS_CORE_DEPTH = 1.2
# Relaxation of the gas alone in the fixed shell before its core density is read, and the
# number of snapshots (50 steps apart) averaged after it.
_CALIBRATION_SNAPSHOTS = 8
_CALIBRATION_DT = 0.005
# The wall layer grows with the count, so one rescaling lands ~2 % short (level-3 EMB:
# 2.46 -> 2.94 for a target of 3); the second pass corrects that.
GAS_CALIBRATION_PASSES = 2


# Mass of a shell vertex while fluid is relaxed around the fixed shell: pair forces of
# O(100) move it by ~1e-10 r_c over a relaxation (and the caller restores its rows).
FIXED_SHELL_MASS = 1e12


def engine_options(config: Config, params: DPDParameters) -> dict:
    """Keyword arguments of `dpdjax.simulate.Simulator` from the ``[dpd]`` section:
    neighbor settings (skin, builder), pair noise, and the shell as a wall species when
    its mutual DPD parameters are zero (its vertex pairs then stay out of the list)."""
    from dpdjax.dpd.neighbors import NeighborSettings

    wall = ()
    if "shell" in params.species:
        s = params.index("shell")
        if params.conservative[s, s] == 0 and params.dissipative[s, s] == 0:
            wall = ("shell",)
    return dict(neighbor_settings=NeighborSettings(skin=config.dpd.skin,
                                                   builder=config.dpd.neighbor_builder),
                noise=config.dpd.noise, wall_species=wall)


def relax_around_fixed_shell(params: DPDParameters, box, species: np.ndarray,
                             positions: np.ndarray, steps: int, dt: float, options: dict,
                             seed: int, kT: float, chunk: int, dtype=None):
    """DPD (Eqs. 1-3, S79-S84) of unit-mass fluid beads around shell vertices at rest.

    The configurational equilibrium does not depend on the masses, so fluid beads get
    mass 1 (the light gas no longer limits dt) and the shell vertices `FIXED_SHELL_MASS`
    and zero velocity (a fixed wall; no membrane force is needed). Used by the gas-count
    calibration (`build_system`) and by `dpdjax.runner.Job.relax_fluid`.

    ``options`` are the simulator's keyword arguments (`engine_options`).

    Returns:
      ``(driver, params, state)`` after ``steps`` (rounded down to a multiple of
      ``chunk``, at least one chunk), so the caller can go on sampling.
    """
    from dpdjax.driver import Driver
    from dpdjax.simulate import Params, Simulator

    mass = np.ones(params.n_species)
    is_shell = np.zeros(len(species), bool)
    if "shell" in params.species:
        mass[params.index("shell")] = FIXED_SHELL_MASS
        is_shell = species == params.index("shell")
    relax_params = dataclasses.replace(params, mass=jnp.asarray(mass, params.mass.dtype))
    driver = Driver(Simulator(relax_params, box, species, **options), chunk)
    dtype = dtype or positions.dtype
    run_params = Params(dpd=relax_params.astype(dtype), dt=jnp.asarray(dt, dtype))
    rng = np.random.default_rng(seed)
    v = rng.normal(scale=math.sqrt(kT), size=positions.shape)
    v[is_shell] = 0.0
    v[~is_shell] -= v[~is_shell].mean(0)
    state = driver.init(run_params, jnp.asarray(positions, dtype), jnp.asarray(v, dtype),
                        seed=seed)
    state, _ = driver.run(run_params, state, max(1, steps // chunk) * chunk)
    return driver, run_params, state


def _calibrate_gas_count(config: Config, params: DPDParameters, vertices: np.ndarray,
                         gas: np.ndarray, core_volume: float, box: np.ndarray) -> dict:
    """The gas count that gives the config's gas density in the bulk of the shell (host).

    The builder counts gas beads as density x the volume at least ``fluid.exclusion``
    from every vertex. At equilibrium the gas spreads into that gap and piles up in a
    dense first layer at the soft wall, so its bulk density falls short: 2.4-2.5 instead
    of 3 on the level-3 and level-4 EMB (measured), which leaves the shell loaded by the
    water's higher pressure at rest. Here the gas alone is relaxed inside the fixed shell
    (DPD at unit mass, dt = 0.005, ``fluid.gas_calibration_steps`` steps), its density
    is averaged over `_CALIBRATION_SNAPSHOTS` snapshots in the core (farther than
    `GAS_CORE_DEPTH` from every vertex, volume ``core_volume``), and the count is scaled
    by target / measured (`build_system` does this `GAS_CALIBRATION_PASSES` times).
    """
    from scipy.spatial import cKDTree

    n_v, n_g = len(vertices), len(gas)
    species = np.concatenate([np.full(n_v, params.index("shell")),
                              np.full(n_g, params.index("gas"))]).astype(np.int32)
    chunk = 50
    driver, run_params, state = relax_around_fixed_shell(
        params, box, species, np.concatenate([vertices, gas]),
        config.fluid.gas_calibration_steps, _CALIBRATION_DT,
        engine_options(config, params),
        config.system.seed + 104729, config.system.kT, chunk)
    tree = cKDTree(vertices, boxsize=box)
    counts = []
    for _ in range(_CALIBRATION_SNAPSHOTS):
        state, _ = driver.run(run_params, state, chunk)
        distance, _ = tree.query(np.mod(np.asarray(state.positions[n_v:]), box))
        counts.append(int(np.sum(distance > GAS_CORE_DEPTH)))
    measured = float(np.mean(counts)) / core_volume
    target = config.fluid.gas_density
    info = {"initial_count": n_g, "core_volume": core_volume,
            "core_density_measured": measured,
            "core_density_error": float(np.std(counts) / np.sqrt(len(counts)) / core_volume),
            "target_density": target}
    info["count"] = int(round(n_g * target / measured)) if measured > 0 else n_g
    return info


def _maxwell_boltzmann(masses: np.ndarray, kT, rng: np.random.Generator):
    """Velocities at ``kT`` (scalar or per bead), zero total momentum."""
    v = rng.normal(size=(len(masses), 3)) * np.sqrt(kT / masses)[:, None]
    momentum = (masses[:, None] * v).sum(0)
    return v - momentum / masses.sum()


def build_for_checkpoint(config: Config, checkpoint: dict
                         ) -> tuple[System, np.ndarray, np.ndarray]:
    """`build_system` with the bead counts of a checkpoint (`dpdjax.io.read_checkpoint`).

    The gas count comes from the checkpoint, so a restart does not repeat the
    calibration, whose relaxation need not give the same count on another machine; a
    checkpoint written before the calibration existed gets the builder's own count.
    """
    if checkpoint.get("gas_count") is not None:
        return build_system(config, gas_count=checkpoint["gas_count"])
    fluid = dataclasses.replace(config.fluid, gas_calibration_steps=0)
    return build_system(dataclasses.replace(config, fluid=fluid))


def build_system(config: Config, gas_count: int | None = None
                 ) -> tuple[System, np.ndarray, np.ndarray]:
    """A `System` and its initial ``positions [N, 3]`` and ``velocities [N, 3]``.

    Args:
      config: a validated `Config`.
      gas_count: place exactly this many gas beads and skip the calibration (a restart
        takes the count of its checkpoint, so the bead order matches on any machine).

    Returns:
      ``(system, positions, velocities)``; positions wrapped into ``[0, box)``, arrays
      of the config's dtype (NumPy).
    """
    from scipy.spatial import cKDTree

    from dpdjax.obmd import setup as open_setup

    sysc, fluid = config.system, config.fluid
    dtype = np.dtype(config.run.dtype)
    box = open_setup.periodic_box(config)       # an open system: x lengthened by the gap
    rng = np.random.default_rng(sysc.seed)
    kind = sysc.shell
    shell = None
    t0 = time.perf_counter()
    if kind != "none":
        surface = make_shell_mesh(config)
        _check_impermeable(config, surface)
        shell = shell_model(config, surface)
        vertices = np.mod(surface.vertices + shell.centre, box)
        log.info("mesh: %s shell, %d vertices, %d triangles (%.1f s)", kind,
                 surface.n_vertices, len(surface.triangles), time.perf_counter() - t0)
    else:
        vertices = np.zeros((0, 3))

    water_mass = WATER_MASS_DENSITY / fluid.water_density
    masses = {"water": water_mass}
    if shell is not None:
        masses["gas"] = fluid.gas_mass_density / fluid.gas_density
        masses["shell"] = shell.vertex_mass
    params = make_parameters(masses, dict(config.conservative), dict(config.dissipative),
                             kT=sysc.kT, kernel_power=dict(config.kernel_power))

    def sites_for(density):
        sites = _lattice(box, LATTICE_OVERFILL * density)
        site_volume = float(np.prod(box)) / len(sites)
        if shell is None:
            return sites, np.zeros(len(sites), bool), np.full(len(sites), np.inf), site_volume
        inside = _inside(sites, shell.mesh, shell.centre, box)
        distance, _ = cKDTree(vertices, boxsize=box).query(sites)
        return sites, inside, distance, site_volume

    sites, inside, distance, site_volume = sites_for(fluid.water_density)
    clear = distance >= fluid.exclusion
    water = _thin(sites[~inside & clear], fluid.water_density, site_volume, rng)
    if config.boundary.is_open:               # thin buffers unless a relaxation follows
        water = open_setup.open_fluid(
            config, water, rng, thin=shell is None or config.run.equilibrate_steps == 0)
    parts = [vertices]
    species = [np.full(len(vertices), params.index("shell") if shell else 0)]
    gas = np.zeros((0, 3))
    if shell is not None:
        gsites, ginside, gdistance, gvol = sites_for(fluid.gas_density)
        keep = ginside & (gdistance >= fluid.exclusion)
        if not keep.any():
            raise ConfigError(f"fluid.exclusion: {fluid.exclusion} leaves no room for gas "
                              "inside the shell; allowed: a smaller exclusion")
        gas = _thin(gsites[keep], fluid.gas_density, gvol, rng)
        core_volume = gvol * float(np.sum(ginside & (gdistance > GAS_CORE_DEPTH)))
        calibrate = (gas_count is None and fluid.gas_calibration_steps > 0
                     and core_volume > 0)
        calibration = {}
        if gas_count is not None or calibrate:
            # a new count is placed on a lattice twice as dense (room for up to ~2.3x)
            fine = _lattice(box, 2 * LATTICE_OVERFILL * fluid.gas_density)
            fine_distance, _ = cKDTree(vertices, boxsize=box).query(fine)
            allowed = fine[_inside(fine, shell.mesh, shell.centre, box)
                           & (fine_distance >= fluid.exclusion)]

            def place(count):
                return allowed[np.sort(rng.choice(len(allowed), size=count, replace=False))]

        if gas_count is not None:
            if not 0 <= gas_count <= len(allowed):
                raise ConfigError(f"gas_count: {gas_count}; allowed: 0 to {len(allowed)}")
            gas = place(gas_count)
            calibration = {"count": gas_count, "given": True}
        elif calibrate:
            passes = []
            t1 = time.perf_counter()
            log.info("gas calibration: %d passes of %d steps around the fixed shell ...",
                     GAS_CALIBRATION_PASSES, fluid.gas_calibration_steps)
            for _ in range(GAS_CALIBRATION_PASSES):
                info = _calibrate_gas_count(config, params, vertices, gas, core_volume, box)
                passes.append(info)
                gas = place(min(info["count"], len(allowed)))
            calibration = {"passes": passes, "count": len(gas)}
            log.info("gas calibration: %d gas beads (%.1f s)", len(gas),
                     time.perf_counter() - t1)
        parts.append(gas)
        species.append(np.full(len(gas), params.index("gas")))
    parts.append(water)
    species.append(np.full(len(water), params.index("water")))
    if config.boundary.is_open:                # parked slots for the insertions
        spare = open_setup.spare_slots(config, sum(len(p) for p in parts))
        parts.append(np.column_stack([np.full(spare, float(sysc.box[0]) + GAP / 2),
                                      rng.uniform(0, box[1], spare),
                                      rng.uniform(0, box[2], spare)]))
        species.append(np.full(spare, params.index("water")))
    positions = np.mod(np.concatenate(parts), box)
    species = np.concatenate(species).astype(np.int32)
    bead_masses = np.asarray(params.mass)[species]
    start_kT = np.full(len(species), float(sysc.kT))
    if shell is not None:
        start_kT[species == params.index("shell")] *= SHELL_START_TEMPERATURE
    velocities = _maxwell_boltzmann(bead_masses, start_kT, rng)
    if config.boundary.is_open:
        velocities[positions[:, 0] >= float(sysc.box[0])] = 0.0
    gas_index = np.arange(len(vertices), len(vertices) + len(gas), dtype=np.int32)
    if dtype == np.float32:
        params = params.astype(jnp.float32)
    system = System(config, box, species, params, shell, dtype, gas_index,
                    calibration if shell is not None else {})
    counts = ", ".join(f"{name} {count}" for name, count in system.counts().items())
    log.info("placement: %d beads (%s) in a %s box (%.1f s)", len(species), counts,
             " x ".join(f"{b:g}" for b in box), time.perf_counter() - t0)
    return system, positions.astype(dtype), velocities.astype(dtype)
