"""Planar Couette flow of DPD water between two walls of shell-spaced beads (S4.3).

The set-up and analysis behind the no-slip measurement of ``experiments/no_slip.py``
(which see for the physics and the full runs): SI S4.3 chooses the water-shell pair
parameters to give "the no-slip boundary condition between the shell surface and the
phases"; here the shell is a flat wall of beads at the EMB mesh's vertex spacing.

* Geometry (`build`): a periodic box with two walls of wall beads on a periodic
  triangular lattice (`wall_lattice`) whose edge is the mean edge of the EMB mesh
  (`emb_mean_edge`), in the planes ``z_A = L_z / 4`` and ``z_B = 3 L_z / 4``: two
  channels of width ``H = L_z / 2`` (**between the planes of the wall-bead centres**).
  Wall A moves at ``+U e_x``, wall B at ``-U e_x``. The wall beads are a species of
  their own with the water pair parameters of the shell (``a_ws``, ``gamma_ws``, the S80
  kernel power ``k_ws``), none among themselves, and a mass (``WALL_MASS``) that makes
  them ballistic under the modified velocity-Verlet (S81-S84). Water (Groot-Warren,
  Eqs. 1-3 with S79, S80) fills the volume farther than ``EXCLUSION`` from the planes.
* Run (`run_couette`): thermalize at rest, a pilot for the wall friction, the water's
  mean velocity reset to the Couette profile of the pilot's slip length
  (`reset_profile`), equilibrate, produce (sampled by `make_sample_fn`).
* Analysis (`analyse`): per-sample bulk lines of ``v_x(z)`` per channel
  (`profile_fits`); slip length of each wall face ``b = n (v_line(z_w) - U_w) / s``
  (``b = 0`` no-slip at the bead plane, ``b > 0`` slip); Navier friction from the
  fluid's force on the walls (`wall_friction`); shear stress, viscosity, temperatures,
  depletion layer, and the impermeability and ballistic-wall checks. Errors are block
  averages (`dpdjax.observables.block_average`) of delta-method series (`linearised`).
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax import mesh as meshlib
from dpdjax._pytree import Replace
from dpdjax.dpd import make_parameters
from dpdjax.dpd.defaults import DEFAULT_CONSERVATIVE, DEFAULT_DISSIPATIVE, DEFAULT_KERNEL_POWER
from dpdjax.driver import Driver
from dpdjax.observables import block_average
from dpdjax.rheology import StatePoint, kinetic_theory
from dpdjax.simulate import Params, Simulator

__all__ = ["CouetteSpec", "QUICK", "Setup", "build", "run_couette", "analyse",
           "profile_fits", "wall_friction", "channel_coordinate", "make_sample_fn",
           "reset_profile", "kinetic_theory_viscosity", "emb_mean_edge", "wall_lattice",
           "pooled_viscosity", "navier_slip_lengths", "friction_vs_gamma", "linearised"]

# The EMB mesh whose vertex spacing the walls copy (Table S3 radius; level of configs/emb).
EMB_RADIUS, EMB_LEVEL = 4.0, 4
# Pair parameters of dpdjax.config: Groot-Warren water, water-shell repulsion and friction.
A_WW = DEFAULT_CONSERVATIVE[("water", "water")]
GAMMA_WW = DEFAULT_DISSIPATIVE[("water", "water")]
A_WS = DEFAULT_CONSERVATIVE[("shell", "water")]
GAMMA_WS = DEFAULT_DISSIPATIVE[("shell", "water")]
K_WW = DEFAULT_KERNEL_POWER[("water", "water")]
K_WS = DEFAULT_KERNEL_POWER[("shell", "water")]
WATER_DENSITY = 3.0
# dpdjax.system keeps fluid beads this far from shell vertices at the start.
EXCLUSION = 0.8
# The fluid's drag and random kicks change a wall bead's velocity by ~1e-7 over a run at
# this mass (reported as wall_velocity_drift_max), i.e. the walls are ballistic.
WALL_MASS = 1e8
# The pilot's slip estimate only sets the initial profile; a slip beyond this many
# channel widths is indistinguishable from a plug at rest.
MAX_INITIAL_SLIP_IN_H = 20.0


@dataclasses.dataclass(frozen=True)
class CouetteSpec(Replace):
    """What a Couette run varies (defaults: the full runs of ``experiments/no_slip.py``).

    Attributes:
      a_ws: water-wall repulsion (dpdjax.config's water-shell value).
      gamma_ww: the water's friction (Groot-Warren's 4.5; an EMB run's viscosity-matched
        value is `dpdjax.viscosity.phase_frictions`'s).
      kernel_power, kernel_power_ws: k of S80 between water beads, water and wall beads.
      u: wall speed U (r_c / tau).
      lx, ly: target box sides along x, y (the lattice rounds them); lz: box z = 2 H.
      dt: time step (tau).
      thermalize, pilot, equilibrate, production: stage lengths (tau).
      sample_dt: time between samples (tau); bin_width: of the v_x(z) profile (r_c).
      fit_margin: bins closer than this to a wall plane are left out of the bulk fits.
      initial_slip: the slip length of the profile the equilibration starts from (None:
        the pilot's estimate).
    """

    a_ws: float = A_WS
    gamma_ww: float = GAMMA_WW
    kernel_power: float = K_WW
    kernel_power_ws: float = K_WS
    u: float = 2.0
    lx: float = 10.0
    ly: float = 6.0
    lz: float = 12.0
    dt: float = 0.01
    thermalize: float = 3.0
    pilot: float = 5.0
    equilibrate: float = 15.0
    production: float = 60.0
    sample_dt: float = 0.1
    bin_width: float = 0.2
    fit_margin: float = 1.5
    initial_slip: float | None = None


QUICK = CouetteSpec(lx=5.0, ly=3.0, thermalize=1.0, pilot=1.0, equilibrate=1.0,
                    production=6.0)
"""The quick run: a 5 x 3 r_c wall, 6 tau of sampling (~1 min on 2 cores)."""


def kinetic_theory_viscosity(gamma=GAMMA_WW, density=WATER_DENSITY, kT=1.0, k=1.0):
    """Kinetic-theory eta of a DPD fluid with the S80 kernel (no conservative part):
    `dpdjax.rheology.kinetic_theory` (Groot & Warren's 0.958 at gamma = 4.5, rho = 3,
    k = 1). Used for the pilot's initial profile and as a reference only."""
    return kinetic_theory(StatePoint(A_WW, gamma, k, rho=density, kT=kT))["eta"]


def emb_mean_edge() -> float:
    """Mean edge length of the level-4 icosphere of radius 4 (the EMB mesh)."""
    m = meshlib.icosphere(EMB_RADIUS, EMB_LEVEL)
    e = m.edges
    return float(np.linalg.norm(m.vertices[e[:, 0]] - m.vertices[e[:, 1]], axis=1).mean())


def wall_lattice(edge: float, length_x: float, length_y: float):
    """A periodic triangular lattice of edge ``edge`` close to ``length_x x length_y``.

    Returns:
      ``(points [n, 2], (L_x, L_y))``: the lattice and the periodic sides it fills
      exactly (``n_x`` columns of ``edge``, an even number ``n_y`` of rows of ``edge
      sqrt(3) / 2``).
    """
    nx = max(7, round(length_x / edge))
    row = edge * np.sqrt(3.0) / 2.0
    ny = max(8, 2 * round(length_y / row / 2))
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    x = (i + 0.5 * (j % 2)) * edge
    return np.stack([x.ravel(), (j * row).ravel()], 1), (nx * edge, ny * row)


@dataclasses.dataclass
class Setup:
    """One Couette system: beads, parameters and the wall geometry (host arrays)."""

    positions: np.ndarray
    velocities: np.ndarray
    species: np.ndarray
    params: object
    box: np.ndarray
    z_walls: np.ndarray   # [2] planes of wall A, wall B
    u_walls: np.ndarray   # [2] x velocities of wall A, wall B
    n_wall: int           # beads per wall; walls first (A, B), then water
    edge: float

    @property
    def width(self) -> float:
        return float(self.box[2] / 2)

    @property
    def area(self) -> float:
        return float(self.box[0] * self.box[1])

    @property
    def water(self) -> slice:
        return slice(2 * self.n_wall, None)


def build(gamma_ws: float, spec: CouetteSpec, seed: int) -> Setup:
    """Walls at ``+-U``, water at rest (Maxwell-Boltzmann at k_BT = 1) beside them."""
    edge = emb_mean_edge()
    lattice, (lx, ly) = wall_lattice(edge, spec.lx, spec.ly)
    lz = spec.lz
    z_walls = np.array([lz / 4, 3 * lz / 4])
    u_walls = np.array([spec.u, -spec.u])
    rng = np.random.default_rng(seed)
    # uniform in the two slabs farther than EXCLUSION from both planes
    slab = lz / 2 - 2 * EXCLUSION
    n_water = int(round(WATER_DENSITY * lx * ly * 2 * slab))
    s = rng.uniform(0, 2 * slab, n_water)
    z = z_walls[0] + EXCLUSION + s + (s >= slab) * 2 * EXCLUSION
    water = np.column_stack([rng.uniform(0, lx, n_water), rng.uniform(0, ly, n_water),
                             np.mod(z, lz)])
    walls = [np.column_stack([lattice, np.full(len(lattice), zw)]) for zw in z_walls]
    v_water = rng.normal(size=(n_water, 3))
    v_water -= v_water.mean(0)
    v_wall = np.zeros((2 * len(lattice), 3))
    v_wall[: len(lattice), 0], v_wall[len(lattice):, 0] = u_walls
    params = make_parameters(
        {"water": 1.0, "wall": WALL_MASS},
        conservative={("water", "water"): A_WW, ("water", "wall"): spec.a_ws,
                      ("wall", "wall"): 0.0},
        dissipative={("water", "water"): spec.gamma_ww, ("water", "wall"): gamma_ws,
                     ("wall", "wall"): 0.0},
        kernel_power={("water", "water"): spec.kernel_power,
                      ("water", "wall"): spec.kernel_power_ws, ("wall", "wall"): 1.0})
    return Setup(np.concatenate(walls + [water]), np.concatenate([v_wall, v_water]),
                 np.concatenate([np.ones(2 * len(lattice), np.int32),
                                 np.zeros(n_water, np.int32)]),
                 params, np.array([lx, ly, lz]), z_walls, u_walls, len(lattice), edge)


def channel_coordinate(z, setup: Setup):
    """``(channel, zeta)``: channel 0 lies above wall A, 1 above wall B; zeta in [0, H)."""
    local = np.mod(z - setup.z_walls[0], setup.box[2])
    channel = (local >= setup.width).astype(int)
    return channel, local - channel * setup.width


def make_sample_fn(setup: Setup, n_bins: int):
    """``(params, state) -> dict``: per-bin water sums, wall forces and the checks."""
    n_wall, lz = setup.n_wall, float(setup.box[2])
    z_walls, u_walls = jnp.asarray(setup.z_walls), jnp.asarray(setup.u_walls)
    water = setup.water
    z0 = jnp.asarray(setup.positions[water, 2])
    channel0 = jnp.floor((z0 - z_walls[0]) / (lz / 2))
    wall_velocity = jnp.zeros((2, 3)).at[:, 0].set(u_walls)
    bin_width = lz / n_bins

    def sample(params, state):
        md = state.md
        x, v, f = md.positions, md.velocities, md.forces
        vw = v[water]
        bins = jnp.clip(jnp.floor(x[water, 2] / bin_width).astype(jnp.int32), 0, n_bins - 1)

        def per_bin(values):
            return jax.ops.segment_sum(values, bins, num_segments=n_bins)

        channel = jnp.floor((z0 + md.displacement[water, 2] - z_walls[0]) / (lz / 2))
        wall_v = v[: 2 * n_wall].reshape(2, n_wall, 3)
        wall_z = x[: 2 * n_wall, 2].reshape(2, n_wall)
        return {
            "count": per_bin(jnp.ones_like(vw[:, 0])),
            "vx": per_bin(vw[:, 0]),
            "vx2": per_bin(vw[:, 0] ** 2),
            "vyz2": per_bin(vw[:, 1] ** 2 + vw[:, 2] ** 2),
            "wall_force_x": f[: 2 * n_wall, 0].reshape(2, n_wall).sum(1),
            "wall_velocity_drift": jnp.max(jnp.abs(wall_v - wall_velocity[:, None, :])),
            "wall_z_drift": jnp.max(jnp.abs(wall_z - z_walls[:, None])),
            "crossed": jnp.sum(channel != channel0),
        }

    return sample


def linearised(f, means, series):
    """Delta-method series of ``f(means)``: ``f(m) + grad f(m) . (x(t) - m)``."""
    m = np.asarray(means, float)
    steps = 1e-6 * np.maximum(1.0, np.abs(m))
    grad = np.array([(f(m + h) - f(m - h)) / (2 * h[k])
                     for k, h in enumerate(np.diag(steps))])
    return f(m) + (np.asarray(series) - m[:, None]).T @ grad


def profile_fits(setup: Setup, samples, fit_margin: float, n_bins: int):
    """Per-sample bulk line of each channel: ``v_line`` at its lower and upper plane, slope.

    Returns:
      ``[2 channels, 3 (v_lower, slope, v_upper), T]`` and the bulk-bin mask ``[n_bins]``.
    """
    centres = (np.arange(n_bins) + 0.5) * setup.box[2] / n_bins
    channel, zeta = channel_coordinate(centres, setup)
    bulk = (zeta > fit_margin) & (zeta < setup.width - fit_margin)
    fits = []
    for c in (0, 1):
        keep = bulk & (channel == c)
        # least squares over the sample's bulk beads (bin-centre heights): bins weighted
        # by their counts, so an empty bin in a small box is simply absent
        w, z = samples["count"][:, keep], zeta[keep]
        sum_v = samples["vx"][:, keep]
        s0, s1, s2 = w.sum(1), w @ z, w @ z**2
        t0, t1 = sum_v.sum(1), sum_v @ z
        slope = (s0 * t1 - s1 * t0) / (s0 * s2 - s1**2)
        v_low = (t0 - slope * s1) / s0
        fits.append([v_low, slope, v_low + slope * setup.width])
    return np.asarray(fits), bulk


def wall_friction(setup: Setup, fits, force):
    """Navier friction ``lambda`` of walls A and B: per-sample means and linearised series.

    ``F_w = -lambda A sum_faces (U_w - v_line(z_w))``; wall A is the lower plane of
    channel 0 and the upper plane of channel 1, wall B the reverse.
    """
    u = setup.u_walls
    slip_a = (u[0] - fits[0, 0]) + (u[0] - fits[1, 2])
    slip_b = (u[1] - fits[0, 2]) + (u[1] - fits[1, 0])
    series = np.stack([force[:, 0], slip_a, force[:, 1], slip_b])
    means = series.mean(1)
    area = setup.area
    return linearised(lambda p: -(p[0] / p[1] + p[2] / p[3]) / (2 * area), means, series)


def analyse(setup: Setup, samples, fit_margin: float, n_bins: int) -> dict:
    """Slip lengths, friction, stress, viscosity, temperatures and checks of one run."""
    fits, bulk = profile_fits(setup, samples, fit_margin, n_bins)
    u, area = setup.u_walls, setup.area
    count = samples["count"]
    total = count.sum(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_v = samples["vx"].sum(0) / total
        t_x = samples["vx2"].sum(0) / total - mean_v**2
        t_yz = samples["vyz2"].sum(0) / total / 2
    bin_width = setup.box[2] / n_bins
    density = count.mean(0) / (area * bin_width)

    def faces_of(c, series):
        means = series.mean(1)
        lower, upper = (0, 1) if c == 0 else (1, 0)
        out = {}
        for name, k, n, w in (("lower", 0, 1, lower), ("upper", 2, -1, upper)):
            b_t = linearised(lambda p, k=k, n=n, uw=u[w]: n * (p[k] - uw) / p[1],
                             means, series)
            b, b_err = block_average(b_t)
            out[name] = {"wall": "AB"[w], "b": b, "b_error": b_err, "_series": b_t}
        return out

    channels, face_series = [], []
    for c in (0, 1):
        series = fits[c]
        faces = faces_of(c, series)
        face_series += [faces[k].pop("_series") for k in ("lower", "upper")]
        slope, slope_err = block_average(series[1])
        half = len(series[1]) // 2
        channels.append({
            "slope": slope, "slope_error": slope_err,
            "slope_first_half": float(series[1][:half].mean()),
            "slope_second_half": float(series[1][half:].mean()),
            "v_at_lower_plane": float(series[0].mean()),
            "v_at_upper_plane": float(series[2].mean()), "faces": faces})
    b_mean, b_mean_err = block_average(np.mean(face_series, axis=0))
    force = samples["wall_force_x"]
    lam, lam_err = block_average(wall_friction(setup, fits, force))
    # the fluid drags wall A (+U) towards -x and wall B towards +x, each on two faces
    sigma_t = (-force[:, 0] + force[:, 1]) / (4 * area)
    rate_t = (np.abs(fits[0, 1]) + np.abs(fits[1, 1])) / 2
    sigma, sigma_err = block_average(sigma_t)
    rate, rate_err = block_average(rate_t)
    eta, eta_err = block_average(linearised(lambda p: p[0] / p[1],
                                            [sigma_t.mean(), rate_t.mean()],
                                            np.stack([sigma_t, rate_t])))
    t_yz_t = samples["vyz2"].sum(1) / count.sum(1) / 2
    t_yz_mean, t_yz_err = block_average(t_yz_t)
    populated = count.mean(0) >= 1  # bins of the depleted layer hold < 1 bead per sample
    centres = (np.arange(n_bins) + 0.5) * bin_width
    return {
        "channels": channels,
        "b_profile": b_mean, "b_profile_error": b_mean_err,
        "friction": lam, "friction_error": lam_err,
        "shear_stress": sigma, "shear_stress_error": sigma_err,
        "wall_force_x_mean": force.mean(0).tolist(),
        "shear_rate": rate, "shear_rate_error": rate_err,
        "viscosity": eta, "viscosity_error": eta_err,
        "temperature_yz": t_yz_mean, "temperature_yz_error": t_yz_err,
        "temperature_x_bulk": float(np.mean(t_x[bulk])),
        "temperature_yz_bin_range": [float(np.min(t_yz[populated])),
                                     float(np.max(t_yz[populated]))],
        "bulk_density": float(density[bulk].mean()),
        "depletion_half_density_distance": depletion_edges(centres, density, setup, bulk),
        "crossed_max": int(samples["crossed"].max()),
        "wall_velocity_drift_max": float(samples["wall_velocity_drift"].max()),
        "wall_z_drift_max": float(samples["wall_z_drift"].max()),
        "profile": {"z": centres.tolist(), "v_x": np.nan_to_num(mean_v).tolist(),
                    "density": density.tolist(),
                    "temperature_yz": np.nan_to_num(t_yz).tolist()},
    }


def depletion_edges(centres, density, setup: Setup, bulk):
    """Distance from each wall plane (each side) to the first bin at half the bulk density."""
    half = 0.5 * density[bulk].mean()
    out = []
    for zw in setup.z_walls:
        for direction in (1, -1):
            d = np.mod(direction * (centres - zw), setup.box[2])
            reached = np.sort(d[density >= half])
            out.append(float(reached[0]) if len(reached) else float("nan"))
    return out


def reset_profile(state, setup: Setup, slip: float):
    """Water velocities with each channel's mean profile set to Couette with slip ``slip``.

    The current profile (a line fitted per channel) is replaced by ``U_l + (U_u - U_l)
    (zeta + b) / (H + 2 b)``; the fluctuations about it are kept.
    """
    v = np.array(state.velocities)
    z = np.asarray(state.positions)[setup.water, 2]
    channel, zeta = channel_coordinate(z, setup)
    vx = v[setup.water, 0]
    u, width = setup.u_walls, setup.width
    for c, (lower, upper) in enumerate(((0, 1), (1, 0))):
        m = channel == c
        fit = np.polyfit(zeta[m], vx[m], 1)
        target = u[lower] + (u[upper] - u[lower]) * (zeta[m] + slip) / (width + 2 * slip)
        vx[m] += target - np.polyval(fit, zeta[m])
    v[setup.water, 0] = vx
    md = dataclasses.replace(state.md, velocities=jnp.asarray(v, state.velocities.dtype))
    return dataclasses.replace(state, md=md)


def run_couette(gamma_ws: float, spec: CouetteSpec, seed: int, log=print):
    """Thermalize, pilot, reset, equilibrate and sample one ``gamma_ws``.

    Args:
      gamma_ws: water-wall friction.
      spec: the run (`CouetteSpec`, e.g. `QUICK`).
      seed: placement seed (the noise seed is ``seed + 1``).
      log: called with one summary line.

    Returns:
      ``(result, setup)``: `analyse`'s dict with the run's checks over all stages
      (``crossed_max_all_stages``, ``wall_velocity_drift_max_all_stages``), timings and
      counts; the `Setup`.
    """
    setup = build(gamma_ws, spec, seed)
    every = max(1, int(round(spec.sample_dt / spec.dt)))
    chunk = every * max(1, 200 // every)
    n_bins = int(round(setup.box[2] / spec.bin_width))
    sim = Simulator(setup.params, setup.box, setup.species,
                    sample=make_sample_fn(setup, n_bins), sample_every=every)
    driver = Driver(sim, chunk_steps=chunk)
    params = Params(dpd=setup.params, dt=jnp.asarray(spec.dt, setup.positions.dtype))

    def steps(time_units):
        return chunk * max(1, int(round(time_units / spec.dt / chunk)))

    t0 = time.perf_counter()
    state = driver.init(params, jnp.asarray(setup.positions), jnp.asarray(setup.velocities),
                        seed=seed + 1)
    state, thermal = driver.run(params, state, steps(spec.thermalize))
    state, pilot = driver.run(params, state, steps(spec.pilot))
    fits, _ = profile_fits(setup, pilot, spec.fit_margin, n_bins)
    pilot_friction = float(wall_friction(setup, fits, pilot["wall_force_x"]).mean())
    eta_ref = kinetic_theory_viscosity(spec.gamma_ww, k=spec.kernel_power)
    slip0 = (MAX_INITIAL_SLIP_IN_H * setup.width if pilot_friction <= 0 else
             min(eta_ref / pilot_friction, MAX_INITIAL_SLIP_IN_H * setup.width))
    if spec.initial_slip is not None:      # a prescribed start profile instead
        slip0 = spec.initial_slip
    state = reset_profile(state, setup, slip0)
    state, eq = driver.run(params, state, steps(spec.equilibrate))
    t1 = time.perf_counter()
    state, samples = driver.run(params, state, steps(spec.production))
    wall_s = time.perf_counter() - t0
    result = analyse(setup, samples, spec.fit_margin, n_bins)
    crossed = max(int(s["crossed"].max()) for s in (thermal, pilot, eq, samples))
    drift = max(float(s["wall_velocity_drift"].max()) for s in (thermal, pilot, eq, samples))
    result.update({
        "gamma_ws": gamma_ws, "pilot_friction": pilot_friction, "initial_slip": slip0,
        "production_time": steps(spec.production) * spec.dt,
        "steps_total": driver.stats.steps, "crossed_max_all_stages": crossed,
        "wall_velocity_drift_max_all_stages": drift,
        "wall_s": wall_s, "before_production_s": t1 - t0,
        "steps_per_s_production": steps(spec.production) / (wall_s - (t1 - t0)),
        "n_water": int(len(setup.positions) - 2 * setup.n_wall),
        "n_wall_beads": 2 * setup.n_wall,
        "neighbor_reallocations": driver.stats.reallocations,
    })
    log(f"gamma_ws={gamma_ws:g}: b_profile {result['b_profile']:+.2f}+-"
        f"{result['b_profile_error']:.2f}; friction {result['friction']:.4f}+-"
        f"{result['friction_error']:.4f} (pilot {pilot_friction:.4f}, b0 {slip0:.1f}); "
        f"shear rate {result['shear_rate']:.4f}; eta {result['viscosity']:.3f}+-"
        f"{result['viscosity_error']:.3f}; T_yz {result['temperature_yz']:.4f}; "
        f"crossed {crossed}; wall dv {drift:.1e}; {wall_s:.0f} s")
    return result, setup


# Runs whose viscosity error exceeds this fraction are left out of the pooled viscosity:
# at large slip the bulk shear rate is small and its error (block averaging of a slowly
# relaxing mode) is itself unreliable.
MAX_VISCOSITY_RELATIVE_ERROR = 0.1


def pooled_viscosity(runs, kernel_power, gamma=GAMMA_WW):
    """Error-weighted mean viscosity of the well-sheared runs; ``(eta, error, source)``.

    Falls back to the kinetic-theory value (error: nan) when no run qualifies.
    """
    good = [(r["viscosity"], r["viscosity_error"]) for r in runs
            if 0 < r["viscosity_error"] < MAX_VISCOSITY_RELATIVE_ERROR * r["viscosity"]]
    if not good:
        return kinetic_theory_viscosity(gamma, k=kernel_power), float("nan"), "kinetic theory"
    w = np.array([1 / e**2 for _, e in good])
    eta = float(np.sum(w * [v for v, _ in good]) / w.sum())
    return eta, float(1 / np.sqrt(w.sum())), f"{len(good)} run(s) of this report"


def navier_slip_lengths(runs, eta, eta_error) -> None:
    """Add ``b_navier = eta / lambda`` and its error to each run's dict (in place)."""
    for r in runs:
        lam, lam_err = r["friction"], r["friction_error"]
        r["b_navier"] = eta / lam if lam > 0 else float("inf")
        r["b_navier_error"] = (r["b_navier"] * np.hypot(np.nan_to_num(eta_error) / eta,
                                                        lam_err / lam)
                               if lam > 0 else float("nan"))


def friction_vs_gamma(runs, eta):
    """Weighted line ``lambda = lambda_0 + lambda_1 gamma_ws`` and what it implies.

    In equilibrium the water's structure at the wall does not depend on gamma_ws (only the
    conservative forces and k_BT set it), so the dissipative friction is linear in
    gamma_ws; the intercept is the conservative (corrugation) friction. The gamma_ws that
    the line gives for a slip length of 1 r_c is an extrapolation: it ignores the time
    step limit such a friction would set.
    """
    g = np.array([r["gamma_ws"] for r in runs])
    lam = np.array([r["friction"] for r in runs])
    w = 1.0 / np.array([r["friction_error"] for r in runs]) ** 2
    design = np.column_stack([np.ones_like(g), g]) * np.sqrt(w)[:, None]
    coef, *_ = np.linalg.lstsq(design, lam * np.sqrt(w), rcond=None)
    cov = np.linalg.inv(design.T @ design)
    residual = (lam - coef[0] - coef[1] * g) * np.sqrt(w)
    return {
        "intercept": float(coef[0]), "intercept_error": float(np.sqrt(cov[0, 0])),
        "slope": float(coef[1]), "slope_error": float(np.sqrt(cov[1, 1])),
        "chi2_per_dof": float(residual @ residual / max(1, len(g) - 2)),
        "gamma_ws_for_slip_length_1": float((eta / 1.0 - coef[0]) / coef[1]),
    }
