"""Global area and volume penalties (as offered by Mirheo; not part of the SI model).

``k_A (A - A0)^2 / (2 A0)`` and ``k_V (V - V0)^2 / (2 V0)`` with the total area A and
the enclosed volume V (`dpdjax.geometry`). Useful for
stand-alone tests of a membrane without fluid.
"""

from __future__ import annotations

from dpdjax.geometry import enclosed_volume, surface_area

from .reference import MembraneParams, Reference

__all__ = ["area_penalty", "volume_penalty"]


def area_penalty(positions, ref: Reference, params: MembraneParams):
    excess = surface_area(positions, ref.triangles) - ref.total_area
    return params.area_penalty * excess**2 / (2.0 * ref.total_area)


def volume_penalty(positions, ref: Reference, params: MembraneParams):
    excess = enclosed_volume(positions, ref.triangles) - ref.total_volume
    return params.volume_penalty * excess**2 / (2.0 * ref.total_volume)
