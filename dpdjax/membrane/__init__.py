"""Membrane mechanics: S9 (lim), S14 (orthotropic), S33 (kantor), autodiff forces.

One module per physical term; ``closed_form`` holds the hand-derived forces S39-S63
that the autodiff forces are checked against.
"""

from .axis import anisotropy_axis, axis_components
from .energy import MembraneModel, energy_terms, membrane_energy, membrane_forces
from .kantor import kantor_energy
from .lim import cst_energy, deformation_gradient, invariants, lim_energy
from .orthotropic import anisotropic_energy, axis_invariants, orthotropic_energy
from dpdjax.geometry import enclosed_volume, surface_area

from .penalties import area_penalty, volume_penalty
from .reference import MembraneParams, Reference, dihedral_angles, reference_geometry

__all__ = [
    "MembraneModel", "MembraneParams", "Reference", "reference_geometry",
    "membrane_energy", "membrane_forces", "energy_terms",
    "lim_energy", "cst_energy", "orthotropic_energy", "anisotropic_energy", "kantor_energy",
    "area_penalty", "volume_penalty", "surface_area", "enclosed_volume",
    "deformation_gradient", "invariants", "axis_invariants", "axis_components",
    "anisotropy_axis", "dihedral_angles",
]
