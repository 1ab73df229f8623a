"""Bead species and the DPD pair parameters (SI S4.1: Eqs. 1-3, S79, S80).

A DPD bead belongs to one named species (water, gas, shell, ...). Every unordered pair
of species ``(alpha, beta)`` has a conservative amplitude ``a_ab`` (Eq. 1) and a friction
``gamma_ab`` (Eq. 2); the random amplitude follows from the fluctuation-dissipation
theorem, ``sigma_ab^2 = 2 k_BT gamma_ab`` (S4.1). All pairs share one cutoff ``r_c``;
the kernel power ``k`` of S80 (``w_D = (1 - r/r_c)^(2k)``, ``w_R = sqrt(w_D)``) is one
number for every pair or, as in the RBC models the SI cites for S80, a per-pair table
(e.g. ``k = 1/4`` between a membrane and the fluid for no-slip, ``k = 1`` in the bulk).

`DPDParameters` is a pytree: the tables, masses and ``k_BT`` are leaves (a gradient can
flow to them, ``vmap`` can sweep them); the species names, the cutoff and the kernel
power are static, since they fix the neighbor-list geometry and the kernel's shape.

Validation happens here, once, on the host, before anything is compiled: every error is
a one-line `ValueError` that names the parameter and the allowed range.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Union

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax.dpd.defaults import WATER_CONSERVATIVE, WATER_DISSIPATIVE, WATER_KERNEL_POWER

__all__ = [
    "DEFAULT_CUTOFF",
    "DEFAULT_KT",
    "DEFAULT_SPECIES",
    "DPDParameters",
    "make_parameters",
    "random_fluid",
    "water_parameters",
    "species_index",
    "validate_box",
]

# The Groot-Warren pair defaults (a = 25, gamma = 4.5, k = 1) are WATER_* of
# `dpdjax.dpd.defaults`, with the per-species-pair ones of a coupled run.
# The energy unit is k_BT_0 (Table S1).
DEFAULT_KT = 1.0
# The length unit is r_c (Table S1).
DEFAULT_CUTOFF = 1.0
# The three phases of the contrast-agent models; all beads have the unit mass (Table S1:
# the mass scale is the water mass per bead at rho = 3).
DEFAULT_SPECIES = ("water", "gas", "shell")

TableLike = Union[Mapping[tuple[str, str], float], Sequence[Sequence[float]], np.ndarray, float]


@dataclasses.dataclass(frozen=True)
class DPDParameters:
    """Per-species masses and per-pair DPD tables.

    Attributes:
      mass: ``[S]`` bead mass of each species.
      conservative: ``[S, S]`` symmetric ``a_ab`` of Eq. 1 (energy / length).
      dissipative: ``[S, S]`` symmetric ``gamma_ab`` of Eq. 2 (mass / time).
      kT: ``[]`` thermal energy ``k_BT_0`` that fixes ``sigma`` (S4.1).
      species: static tuple of the ``S`` species names; ``species[s]`` is species id ``s``.
      cutoff: static cutoff radius ``r_c`` of all three forces (S79, S80).
      kernel_power: static kernel power ``k`` of S80: a float (every pair) or an
        ``S x S`` tuple of tuples (per pair, symmetric); see `pair_kernel_powers`.
    """

    mass: jax.Array
    conservative: jax.Array
    dissipative: jax.Array
    kT: jax.Array
    species: tuple[str, ...] = ("water",)
    cutoff: float = DEFAULT_CUTOFF
    kernel_power: float | tuple[tuple[float, ...], ...] = WATER_KERNEL_POWER

    def pair_kernel_powers(self) -> np.ndarray:
        """``[S, S]`` numpy table of the kernel power of every species pair."""
        k = self.kernel_power
        if isinstance(k, tuple):
            return np.asarray(k, dtype=float)
        return np.full((self.n_species, self.n_species), float(k))

    @property
    def random_amplitude(self) -> jax.Array:
        """``[S, S]`` ``sigma_ab = sqrt(2 k_BT gamma_ab)`` (fluctuation-dissipation, S4.1).

        Differentiable everywhere: at ``gamma_ab = 0`` (e.g. the shell-shell pairs) the
        true derivative is infinite; it is taken as 0 there (the square root of a
        ``where``-guarded argument), so that 0 x inf does not make d/dk_BT NaN.
        """
        variance = 2.0 * self.kT * self.dissipative
        positive = variance > 0
        return jnp.where(positive, jnp.sqrt(jnp.where(positive, variance, 1.0)), 0.0)

    @property
    def n_species(self) -> int:
        return len(self.species)

    def index(self, name: str) -> int:
        """Species id of ``name``; a one-line `ValueError` if it is not a species."""
        try:
            return self.species.index(name)
        except ValueError:
            raise ValueError(
                f"species: unknown species {name!r}; allowed: {', '.join(self.species)}"
            ) from None

    def astype(self, dtype) -> "DPDParameters":
        """The same parameters with every leaf cast to ``dtype`` (e.g. for a float32 run)."""
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), self)


jax.tree_util.register_dataclass(
    DPDParameters,
    data_fields=["mass", "conservative", "dissipative", "kT"],
    meta_fields=["species", "cutoff", "kernel_power"],
)


def _table(name: str, value: TableLike, species: tuple[str, ...]) -> np.ndarray:
    """A symmetric ``[S, S]`` float table from a scalar, a square array or a pair mapping."""
    s = len(species)
    if isinstance(value, Mapping):
        table = np.full((s, s), np.nan)
        for key, v in value.items():
            if not (isinstance(key, tuple) and len(key) == 2):
                raise ValueError(f"{name}: keys must be (species, species) pairs, got {key!r}")
            for n in key:
                if n not in species:
                    raise ValueError(
                        f"{name}: unknown species {n!r}; allowed: {', '.join(species)}"
                    )
            i, j = species.index(key[0]), species.index(key[1])
            for p, q in ((i, j), (j, i)):
                if not np.isnan(table[p, q]) and table[p, q] != float(v):
                    raise ValueError(
                        f"{name}: table is not symmetric: ({species[p]}, {species[q]}) given "
                        f"as {table[p, q]} and {float(v)}; allowed: a_ab == a_ba"
                    )
                table[p, q] = float(v)
        missing = [(species[i], species[j]) for i in range(s) for j in range(i, s)
                   if np.isnan(table[i, j])]
        if missing:
            raise ValueError(f"{name}: missing pair(s) {missing}; allowed: every species pair")
        return table
    table = np.asarray(value, dtype=float)
    if table.ndim == 0:
        return np.full((s, s), float(table))
    if table.shape != (s, s):
        raise ValueError(f"{name}: table has shape {table.shape}; allowed: ({s}, {s})")
    if not np.array_equal(table, table.T):
        i, j = np.argwhere(table != table.T)[0]
        raise ValueError(
            f"{name}: table is not symmetric: [{i},{j}]={table[i, j]} but "
            f"[{j},{i}]={table[j, i]}; allowed: a_ab == a_ba"
        )
    if not np.all(np.isfinite(table)):
        raise ValueError(f"{name}: table has non-finite entries; allowed: finite numbers")
    return table


def make_parameters(
    masses: Mapping[str, float],
    conservative: TableLike = WATER_CONSERVATIVE,
    dissipative: TableLike = WATER_DISSIPATIVE,
    kT: float = DEFAULT_KT,
    cutoff: float = DEFAULT_CUTOFF,
    kernel_power: float = WATER_KERNEL_POWER,
) -> DPDParameters:
    """Validated `DPDParameters` from named species.

    Args:
      masses: species name -> bead mass (> 0); the mapping's order fixes the species ids.
      conservative: ``a_ab``: a scalar (all pairs), a symmetric ``[S, S]`` array, or a
        mapping ``{(name_a, name_b): a_ab}`` that covers every unordered pair once (both
        orders allowed only if equal). Any sign is allowed (negative = attractive).
      dissipative: ``gamma_ab`` (>= 0), in any of the forms of ``conservative``.
      kT: ``k_BT_0`` (> 0).
      cutoff: ``r_c`` (> 0).
      kernel_power: ``k`` of S80 (> 0): one number, or a per-pair table in any of the
        forms of ``conservative``. A table whose entries are all equal is stored as that
        number (the single-kernel fast path).

    Returns:
      The parameter pytree, leaves as float arrays of JAX's default float dtype.

    Raises:
      ValueError: one line naming the offending parameter and its allowed range.
    """
    species = tuple(masses)
    if not species:
        raise ValueError("masses: no species given; allowed: at least one species")
    mass = np.array([float(masses[n]) for n in species])
    for n, m in zip(species, mass):
        if not (np.isfinite(m) and m > 0):
            raise ValueError(f"mass: species {n!r} has mass {m}; allowed: mass > 0")
    a = _table("conservative", conservative, species)
    gamma = _table("dissipative", dissipative, species)
    if np.any(gamma < 0):
        i, j = np.argwhere(gamma < 0)[0]
        raise ValueError(
            f"dissipative: gamma[{species[i]}, {species[j]}] = {gamma[i, j]}; allowed: gamma >= 0"
        )
    for name, value in (("kT", kT), ("cutoff", cutoff)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name}: {value}; allowed: {name} > 0")
    k_table = _table("kernel_power", kernel_power, species)
    if not np.all(k_table > 0):
        i, j = np.argwhere(~(k_table > 0))[0]
        raise ValueError(f"kernel_power: k[{species[i]}, {species[j]}] = {k_table[i, j]}; "
                         "allowed: kernel_power > 0")
    if np.all(k_table == k_table.flat[0]):
        kernel_power = float(k_table.flat[0])
    else:
        kernel_power = tuple(tuple(float(x) for x in row) for row in k_table)
    return DPDParameters(
        mass=jnp.asarray(mass),
        conservative=jnp.asarray(a),
        dissipative=jnp.asarray(gamma),
        kT=jnp.asarray(float(kT)),
        species=species,
        cutoff=float(cutoff),
        kernel_power=kernel_power,
    )


def water_parameters(
    a: float = WATER_CONSERVATIVE,
    gamma: float = WATER_DISSIPATIVE,
    kT: float = DEFAULT_KT,
    kernel_power: float = WATER_KERNEL_POWER,
    mass: float = 1.0,
) -> DPDParameters:
    """One-species DPD water (Groot-Warren defaults), the fluid of the validation runs."""
    return make_parameters({"water": mass}, a, gamma, kT, DEFAULT_CUTOFF, kernel_power)


def species_index(params: DPDParameters, names: Sequence[str]) -> np.ndarray:
    """``[N]`` int32 species ids of per-bead species names (unknown name -> ValueError)."""
    lookup = {n: i for i, n in enumerate(params.species)}
    unknown = sorted(set(names) - set(lookup))
    if unknown:
        raise ValueError(
            f"species: unknown species {unknown[0]!r}; allowed: {', '.join(params.species)}"
        )
    return np.array([lookup[n] for n in names], dtype=np.int32)


def validate_box(box, cutoff: float) -> np.ndarray:
    """The box as a ``[3]`` float array, checked against the minimum-image condition.

    A pair force with cutoff ``r_c`` sees a unique periodic image only if every box side
    is at least ``2 r_c``.

    Args:
      box: a scalar (cube) or ``[3]`` side lengths.
      cutoff: ``r_c``.

    Raises:
      ValueError: a side shorter than ``2 r_c`` or not positive.
    """
    sides = np.broadcast_to(np.asarray(box, dtype=float), (3,)).copy()
    for axis, side in zip("xyz", sides):
        if not (np.isfinite(side) and side >= 2.0 * cutoff):
            raise ValueError(
                f"box: side {axis} = {side} is shorter than 2 r_c = {2.0 * cutoff}; "
                f"allowed: box >= 2 r_c in every direction"
            )
    return sides


def random_fluid(key: jax.Array, n: int, box, params: DPDParameters, species=None,
                 dtype=None) -> tuple[jax.Array, jax.Array]:
    """Uniformly random positions and Maxwell-Boltzmann velocities with zero momentum.

    Args:
      key: a ``jax.random`` key.
      n: number of beads.
      box: ``[3]`` box sides.
      params: for the masses and ``k_BT``.
      species: ``[N]`` species ids (None for one species).
      dtype: float dtype of the arrays (default: JAX's default float).

    Returns:
      ``positions [N, 3]`` in ``[0, box)`` and ``velocities [N, 3]``.
    """
    dtype = dtype or jnp.zeros(()).dtype
    kpos, kvel = jax.random.split(key)
    box = jnp.asarray(box, dtype)
    positions = jax.random.uniform(kpos, (n, 3), dtype) * box
    if species is None:
        masses = jnp.broadcast_to(params.mass[0], (n,))
    else:
        masses = params.mass[jnp.asarray(species)]
    masses = masses.astype(dtype)
    velocities = jax.random.normal(kvel, (n, 3), dtype) * jnp.sqrt(
        params.kT.astype(dtype) / masses)[:, None]
    momentum = jnp.sum(masses[:, None] * velocities, axis=0)
    velocities = velocities - momentum / jnp.sum(masses)
    return positions, velocities
