"""The DPD fluid: species and pair tables, pair forces, pair noise, neighbor lists, runs.

SI section S4. `dpdjax.dpd.run` imports jax-md (a ~4 s import); the other modules of
this package do not, except `dpdjax.dpd.neighbors`.
"""

from dpdjax.dpd.forces import PairTerms, dpd_forces, minimum_image, pair_terms, scatter_pair_forces
from dpdjax.dpd.noise import pair_normal, pair_uniform
from dpdjax.dpd.species import (
    DPDParameters,
    make_parameters,
    species_index,
    validate_box,
    water_parameters,
)

__all__ = [
    "DPDParameters",
    "PairTerms",
    "dpd_forces",
    "make_parameters",
    "minimum_image",
    "pair_normal",
    "pair_terms",
    "pair_uniform",
    "scatter_pair_forces",
    "species_index",
    "validate_box",
    "water_parameters",
]
