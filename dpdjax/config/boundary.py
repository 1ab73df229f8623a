"""``[boundary]``: a periodic box, or a system open along x (OBMD, `dpdjax.obmd`).

With ``type = "obmd"`` the ``[system] box`` is the open region ``L x L_y x L_z``; the
periodic box of the simulation is ``L + gap`` long in x (`dpdjax.obmd.OpenBoundary`).
Every default is resolved here (``p_xx`` from the equation of state of the water at its
density and a_ww, USHER's target energy from the buffer density), so the stored config
says what ran. Nothing here imports jax.
"""

from __future__ import annotations

import dataclasses
import math

from .keys import NUMBER, ConfigError, schema, toml_key

BOUNDARY_TYPES = ("periodic", "obmd")
# The empty slab [L, L + gap) of an open box (dpdjax.obmd): 2 r_c keeps the parked
# slots r_c from every active bead.
GAP = 2.0
# p = rho kT + alpha a rho^2 with alpha from dpdjax's own water, p = 23.62 +- 0.02 at
# a = 25, rho = 3 (docs/dpd.md; Groot-Warren's 0.101 gives 25.7, which would compress
# the open region's water by 4.7 %). Measured at a = 25: other a_ww or densities give
# p_xx to a few per cent; set boundary.p_xx for those.
WATER_EOS_ALPHA = (23.62 - 3.0) / (25.0 * 9.0)
# The density an open region may settle at, relative to fluid.water_density, before a
# p_xx is refused as one the water at this a_ww does not reach at its density.
DENSITY_TOLERANCE = 0.05


@dataclasses.dataclass(frozen=True, kw_only=True)
class BoundaryConfig:
    """``[boundary]`` (every default resolved for ``type = "obmd"``)."""

    type: str = toml_key(str, "periodic", BOUNDARY_TYPES, "periodic box or OBMD along x")
    p_xx: float | None = toml_key(NUMBER, None, "positive",
                                  "normal pressure on the buffers (default: the EOS at "
                                  "fluid.water_density and a_ww)")
    p_yx: float = toml_key(NUMBER, 0.0, None, "shear stress P_yx of S4.5 (+e_y on the "
                                              "right buffer)")
    wave_amplitude: float = toml_key(NUMBER, 0.0, "nonnegative",
                                     "dp of the left buffer's p_xx + dp sin(2 pi f t "
                                     "+ phi)")
    wave_frequency: float = toml_key(NUMBER, 0.0, "nonnegative", "f of that wave (1/tau)")
    wave_phase: float = toml_key(NUMBER, 0.0, None,
                                 "phase phi of dp sin(2 pi f t + phi), radians (pi/2: "
                                 "the drive's impulse has no mean, so the open "
                                 "region's fluid does not drift; 0 leaves it a mean "
                                 "velocity ~ dp / (rho L 2 pi f))")
    buffer: float = toml_key(NUMBER, 7.5, "positive", "buffer length x_B (Table S2: 7.5)")
    alpha: float = toml_key(NUMBER, 0.6, "positive", "buffer mass control alpha_B "
                                                     "(Table S2: 0.6)")
    relaxation_steps: float = toml_key(NUMBER, 10.0, "positive",
                                       "tau_B / dt (Table S2: 10)")
    blend: float = toml_key(NUMBER, 0.25, "positive", "fraction of x_B over which the "
                                                      "buffer load weight rises")
    control_every: int = toml_key(int, 10, "positive_int",
                                  "steps between mass-control/insertion steps (10 = "
                                  "tau_B: each inserts the whole deficit; 1 = LAMMPS's "
                                  "nfreq 1, 1.6-1.8x the periodic step: every insertion "
                                  "rebuilds the neighbor list)")
    max_inserts: int = toml_key(int, 32, "positive_int",
                                "most insertions per buffer and control step")
    usher_energy: float | None = toml_key(NUMBER, None, "positive",
                                          "USHER target energy (default: pi a rho_B / 15)")
    usher_step: float = toml_key(NUMBER, 1.0, "positive", "USHER's largest move ds_0")
    usher_iterations: int = toml_key(int, 40, "positive_int", "USHER moves per insertion")
    spare_slots: float = toml_key(NUMBER, 0.1, "nonnegative",
                                  "parked slots beyond the start's beads, as a fraction")
    bins: int | None = toml_key(int, None, "positive_int",
                                "x bins of the profiles (default: one per r_c)")

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def periodic(cls) -> "BoundaryConfig":
        """The record of a config without ``[boundary]`` (every key at its default)."""
        return cls(**{key: spec.default for key, spec in schema(cls).items()})

    @property
    def is_open(self) -> bool:
        return self.type == "obmd"


def eos_density(p: float, a: float, kT: float) -> float:
    """The density at which ``p = rho kT + alpha a rho^2`` (`WATER_EOS_ALPHA`)."""
    c = WATER_EOS_ALPHA * a
    return (-kT + math.sqrt(kT * kT + 4.0 * c * p)) / (2.0 * c)


def boundary_record(values: dict, box, kT: float, density: float, a_ww: float,
                    shell_extent, shell_center) -> BoundaryConfig:
    """The `BoundaryConfig` of checked ``[boundary]`` values, defaults resolved.

    Raises `ConfigError` (one line) for settings an open system cannot run: buffers that
    leave no region of interest, a p_xx the water at this a_ww reaches only far from its
    density, a shell that reaches into a buffer."""
    record = BoundaryConfig(**values)
    if not record.is_open:
        return record
    length = float(box[0])
    xb = record.buffer
    if not 2 * xb + 2.0 <= length:
        raise ConfigError(f"boundary.buffer: {xb:g} leaves no region of interest in "
                          f"system.box x = {length:g}; allowed: x_B <= (L - 2) / 2 = "
                          f"{(length - 2.0) / 2:g}")
    if record.blend > 1:
        raise ConfigError(f"boundary.blend: {record.blend:g}; allowed: 0 < blend <= 1")
    p_xx = record.p_xx
    if p_xx is None:
        p_xx = density * kT + WATER_EOS_ALPHA * a_ww * density ** 2
    rho = eos_density(p_xx, a_ww, kT)
    if abs(rho / density - 1) > DENSITY_TOLERANCE:
        lo, hi = ((density * (1 + s)) * kT + WATER_EOS_ALPHA * a_ww * (density * (1 + s)) ** 2
                  for s in (-DENSITY_TOLERANCE, DENSITY_TOLERANCE))
        raise ConfigError(f"boundary.p_xx: {p_xx:g} holds the water at a_ww = {a_ww:g} at "
                          f"rho = {rho:.3g}, not at fluid.water_density = {density:g}; "
                          f"allowed: {lo:.4g} to {hi:.4g} (within "
                          f"{100 * DENSITY_TOLERANCE:g} % of the density)")
    if shell_extent is not None:
        lo, hi = (shell_center[0] - shell_extent[0] / 2, shell_center[0] + shell_extent[0] / 2)
        if lo < xb + 1.0 or hi > length - xb - 1.0:
            raise ConfigError(f"shell.center: the shell spans x = {lo:.3g}..{hi:.3g}; "
                              f"allowed: inside the region of interest {xb + 1:g}..."
                              f"{length - xb - 1:g} (buffers of {xb:g} plus r_c)")
    usher = record.usher_energy
    if usher is None:
        usher = math.pi * a_ww * record.alpha * density / 15.0
    bins = record.bins if record.bins is not None else max(1, int(round(length)))
    return dataclasses.replace(record, p_xx=float(p_xx), usher_energy=float(usher),
                               bins=int(bins))
