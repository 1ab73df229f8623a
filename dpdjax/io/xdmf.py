"""XDMF (version 3) index of a trajectory file, so that ParaView opens it.

Two temporal collections reference the HDF5 datasets by hyperslab, nothing is copied:
``beads`` (all beads as a poly-vertex cloud with their species) and, when there is a
shell, ``shell`` (the triangle mesh at the unwrapped vertex positions). Open the
``.xdmf`` file in ParaView with the "Xdmf3 Reader".
"""

from __future__ import annotations

import pathlib

import h5py

__all__ = ["write_xdmf"]


def _slab(h5name: str, dataset: str, frame: int, frames: int, n: int, dtype) -> str:
    precision = dtype.itemsize
    kind = "Float"
    return (f'<DataItem ItemType="HyperSlab" Dimensions="{n} 3" Type="HyperSlab">'
            f'<DataItem Dimensions="3 3" Format="XML">{frame} 0 0 1 1 1 1 {n} 3</DataItem>'
            f'<DataItem Dimensions="{frames} {n} 3" NumberType="{kind}" '
            f'Precision="{precision}" Format="HDF">{h5name}:{dataset}</DataItem>'
            f'</DataItem>')


def write_xdmf(h5_path, xdmf_path=None) -> pathlib.Path:
    """Write the XDMF index of ``h5_path`` (default: same name, ``.xdmf``)."""
    h5_path = pathlib.Path(h5_path)
    xdmf_path = pathlib.Path(xdmf_path) if xdmf_path else h5_path.with_suffix(".xdmf")
    name = h5_path.name          # relative: the two files travel together
    with h5py.File(h5_path, "r") as f:
        times = f["frames/time"][()]
        frames = len(times)
        n = int(f.attrs["n_beads"])
        nv = int(f.attrs["n_vertices"])
        dtype = f["frames/positions"].dtype
        n_tri = f["mesh/triangles"].shape[0] if nv else 0
    out = ['<?xml version="1.0" ?>', '<Xdmf Version="3.0">', "<Domain>"]
    out.append('<Grid Name="beads" GridType="Collection" CollectionType="Temporal">')
    for k, t in enumerate(times):
        out.append(f'<Grid Name="beads_{k}" GridType="Uniform"><Time Value="{t:.10g}"/>'
                   f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}"/>'
                   f'<Geometry GeometryType="XYZ">{_slab(name, "/frames/positions", k, frames, n, dtype)}'
                   f'</Geometry><Attribute Name="species" AttributeType="Scalar" Center="Node">'
                   f'<DataItem Dimensions="{n}" NumberType="Int" Precision="4" Format="HDF">'
                   f'{name}:/particles/species</DataItem></Attribute></Grid>')
    out.append("</Grid>")
    if nv:
        out.append('<Grid Name="shell" GridType="Collection" CollectionType="Temporal">')
        for k, t in enumerate(times):
            out.append(f'<Grid Name="shell_{k}" GridType="Uniform"><Time Value="{t:.10g}"/>'
                       f'<Topology TopologyType="Triangle" NumberOfElements="{n_tri}">'
                       f'<DataItem Dimensions="{n_tri} 3" NumberType="Int" Precision="4" '
                       f'Format="HDF">{name}:/mesh/triangles</DataItem></Topology>'
                       f'<Geometry GeometryType="XYZ">'
                       f'{_slab(name, "/frames/shell_positions", k, frames, nv, dtype)}'
                       f'</Geometry></Grid>')
        out.append("</Grid>")
    out += ["</Domain>", "</Xdmf>"]
    xdmf_path.write_text("\n".join(out) + "\n")
    return xdmf_path
