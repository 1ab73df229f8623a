"""The DPD fluid: species and pair tables, pair forces, pair noise, neighbor lists.

SI section S4. `dpdjax.dpd.neighbors` imports jax-md (a ~4 s import); the other
modules of this package do not. Runs are `dpdjax.simulate` (pure) and `dpdjax.driver`.
"""

from dpdjax.dpd.forces import PairTerms, dpd_forces, minimum_image, pair_terms, scatter_pair_forces
from dpdjax.dpd.noise import pair_normal, pair_uniform
from dpdjax.dpd.species import (
    DPDParameters,
    make_parameters,
    random_fluid,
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
    "random_fluid",
    "scatter_pair_forces",
    "species_index",
    "validate_box",
    "water_parameters",
]
