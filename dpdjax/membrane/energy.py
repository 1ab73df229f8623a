"""The total membrane energy and its autodiff forces.

``U = U_el + U_b (+ penalties)`` (S5 split, S9 or S14, S33), one scalar function of the
vertex positions; forces are ``-jax.grad`` of it (S34). Which terms are active is the
static :class:`MembraneModel`; their coefficients are the differentiable
:class:`~dpdjax.membrane.reference.MembraneParams`.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import jax

from .kantor import kantor_energy
from .lim import lim_energy
from .orthotropic import anisotropic_energy
from .penalties import area_penalty, volume_penalty
from .reference import MembraneParams, Reference

__all__ = ["MembraneModel", "membrane_energy", "membrane_forces", "energy_terms"]


@dataclasses.dataclass(frozen=True)
class MembraneModel:
    """Which energy terms are on (static, hashable: a jit argument).

    Attributes:
      elasticity: ``"lim"`` (isotropic S9), ``"orthotropic"`` (S14) or ``"none"``.
      bending: include the Kantor term S33.
      hold_axis: orthotropic only; True differentiates with the axis m held fixed
        (the SI's S39, not a conservative force), False (default) gives the exact
        gradient. See :mod:`dpdjax.membrane.orthotropic`.
      area_penalty, volume_penalty: include the global penalties.
    """

    elasticity: Literal["lim", "orthotropic", "none"] = "lim"
    bending: bool = True
    hold_axis: bool = False
    area_penalty: bool = False
    volume_penalty: bool = False

    def __post_init__(self):
        if self.elasticity not in ("lim", "orthotropic", "none"):
            raise ValueError(f"MembraneModel.elasticity must be 'lim', 'orthotropic' or "
                             f"'none', got {self.elasticity!r}")


def energy_terms(positions, ref: Reference, params: MembraneParams,
                 model: MembraneModel = MembraneModel()) -> dict:
    """Each active term separately, ``{name: scalar}`` (for output and tests)."""
    terms = {}
    if model.elasticity in ("lim", "orthotropic"):
        terms["lim"] = lim_energy(positions, ref, params)
    if model.elasticity == "orthotropic":
        terms["orthotropic"] = anisotropic_energy(positions, ref, params,
                                                  hold_axis=model.hold_axis)
    if model.bending:
        terms["kantor"] = kantor_energy(positions, ref, params)
    if model.area_penalty:
        terms["area_penalty"] = area_penalty(positions, ref, params)
    if model.volume_penalty:
        if not ref.closed:
            raise ValueError("MembraneModel.volume_penalty needs a closed mesh (V0 of an "
                             "open one is 0); allowed: volume_penalty=False for sheets")
        terms["volume_penalty"] = volume_penalty(positions, ref, params)
    return terms


def membrane_energy(positions, ref: Reference, params: MembraneParams,
                    model: MembraneModel = MembraneModel()):
    """Total membrane energy U(x) (scalar). ``positions`` is ``[n, 3]``, unwrapped."""
    return sum(energy_terms(positions, ref, params, model).values())


@functools.partial(jax.jit, static_argnames="model")
def membrane_forces(positions, ref: Reference, params: MembraneParams,
                    model: MembraneModel = MembraneModel()):
    """``-dU/dx``, ``[n, 3]``, jit-compiled (S34)."""
    return -jax.grad(membrane_energy)(positions, ref, params, model)
