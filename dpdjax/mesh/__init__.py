"""Triangulated shells: the Mesh type, generators, OFF/PLY io, quality checks.

Conventions (SI section S2, Figs. S1-S2) are documented in :mod:`dpdjax.mesh.core`:
normals ``n* = xi_12 x xi_13`` point inward on closed meshes (+z on the sheet), and
adjacent-triangle pairs are stored in the Fig. S2 order ``(x1, x2, x3, x4)``.
"""

from .core import Mesh, MeshError
from .generators import GV_DEFAULT_EDGE_LENGTH, gas_vesicle, icosphere, sheet
from .io import read_mesh, read_off, read_ply, write_mesh, write_off, write_ply
from .quality import DEGENERATE_AREA_RATIO, quality_summary, triangle_angles, validate

__all__ = [
    "DEGENERATE_AREA_RATIO",
    "GV_DEFAULT_EDGE_LENGTH",
    "Mesh",
    "MeshError",
    "gas_vesicle",
    "icosphere",
    "quality_summary",
    "read_mesh",
    "read_off",
    "read_ply",
    "sheet",
    "triangle_angles",
    "validate",
    "write_mesh",
    "write_off",
    "write_ply",
]
