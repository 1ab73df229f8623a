"""Read and write triangle meshes as OFF and PLY.

Writers produce ASCII with ``repr`` precision (shortest round-trip float64 text), so a
write/read round trip is exact: same triangles, same coordinates bit for bit. Readers
parse ASCII OFF and ASCII PLY themselves (short, and the errors can name the line);
binary PLY is delegated to meshio. Every reader builds a :class:`Mesh`, so the
constructor's topology checks run, and any failure is one :class:`MeshError` line
naming the file. Vertex groups are not part of either format and are not stored.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np

from .core import Mesh, MeshError

__all__ = ["read_mesh", "read_off", "read_ply", "write_mesh", "write_off", "write_ply"]

PathLike = str | os.PathLike


def _format_rows(array: np.ndarray, prefix: str = "") -> str:
    return "".join(prefix + " ".join(repr(float(v)) if array.dtype.kind == "f" else str(int(v))
                                     for v in row) + "\n" for row in array)


def _os_reason(err: OSError) -> str:
    """An OSError's reason without the file name (the caller names the file once)."""
    return err.strerror or type(err).__name__


@contextlib.contextmanager
def _one_line_errors(path: Path, file_format: str):
    """Turn a reader's failure into one `MeshError` line naming the file."""
    try:
        yield
    except MeshError:  # already names the file (the meshio path)
        raise
    except OSError as err:  # str(err) repeats the file name; strerror does not
        raise MeshError(f"{path}: cannot read: {_os_reason(err)}") from None
    except (ValueError, IndexError, UnicodeDecodeError) as err:
        raise MeshError(f"{path}: malformed {file_format} file: {err}") from None


def _parse_vertices(rows: list[list[str]]) -> np.ndarray:
    """Vertex rows ``x y z ...`` (extra columns ignored) -> ``[n, 3]`` float64."""
    if any(len(row) < 3 for row in rows):
        raise ValueError("a vertex line has fewer than 3 coordinates")
    return np.array([[float(v) for v in row[:3]] for row in rows],
                    dtype=np.float64).reshape(-1, 3)


def _parse_triangles(rows: list[list[str]]) -> np.ndarray:
    """Face rows ``3 i j k`` -> ``[t, 3]`` int64; any other polygon is an error."""
    if any(int(row[0]) != 3 or len(row) < 4 for row in rows):
        raise ValueError("only triangle faces ('3 i j k') are supported")
    return np.array([[int(v) for v in row[1:4]] for row in rows],
                    dtype=np.int64).reshape(-1, 3)


# --------------------------------------------------------------------------- OFF
def write_off(path: PathLike, mesh: Mesh) -> None:
    """Write ``mesh`` as ASCII OFF (vertices at repr precision, faces ``3 i j k``)."""
    text = (f"OFF\n# {mesh.name}\n{mesh.n_vertices} {mesh.n_triangles} {len(mesh.edges)}\n"
            + _format_rows(mesh.vertices) + _format_rows(mesh.triangles, "3 "))
    Path(path).write_text(text)


def read_off(path: PathLike, name: str | None = None) -> Mesh:
    """The `Mesh` of an ASCII OFF file of triangles (``#`` starts a comment), named
    ``name`` or the file stem, its topology validated; a malformed file or an invalid
    mesh raises one `MeshError` line naming the file."""
    path = Path(path)
    with _one_line_errors(path, "OFF"):
        lines = [ln.split("#", 1)[0].split() for ln in path.read_text().splitlines()]
        tokens = [t for t in lines if t]
        if not tokens or not tokens[0][0].endswith("OFF"):
            raise ValueError("missing 'OFF' header")
        head = tokens[0][1:] or tokens[1]
        body = tokens[1:] if tokens[0][1:] else tokens[2:]
        nv, nf = int(head[0]), int(head[1])
        if len(body) < nv + nf:
            raise ValueError(f"expected {nv} vertex and {nf} face lines, found {len(body)}")
        vertices = _parse_vertices(body[:nv])
        triangles = _parse_triangles(body[nv:nv + nf])
    return _build(path, vertices, triangles, name)


# --------------------------------------------------------------------------- PLY
def write_ply(path: PathLike, mesh: Mesh) -> None:
    """Write ``mesh`` as ASCII PLY (double vertices at repr precision, int faces)."""
    header = ("ply\nformat ascii 1.0\n"
              f"comment {mesh.name}\n"
              f"element vertex {mesh.n_vertices}\n"
              "property double x\nproperty double y\nproperty double z\n"
              f"element face {mesh.n_triangles}\n"
              "property list uchar int vertex_indices\nend_header\n")
    Path(path).write_text(header + _format_rows(mesh.vertices)
                          + _format_rows(mesh.triangles, "3 "))


def read_ply(path: PathLike, name: str | None = None) -> Mesh:
    """Read a PLY file of triangles (ASCII parsed here, binary through meshio).

    ASCII files need a ``vertex`` element whose first three properties are x, y, z and a
    ``face`` element with one list property; other elements are skipped. Name, validation
    and errors as in `read_off`.
    """
    path = Path(path)
    with _one_line_errors(path, "PLY"):
        raw = path.read_bytes()
        end = raw.find(b"end_header")
        if not raw.startswith(b"ply") or end < 0:
            raise ValueError("missing 'ply' magic or 'end_header'")
        header = raw[:end].decode("ascii").splitlines()
        fmt = next((ln.split()[1] for ln in header if ln.startswith("format")), None)
        if fmt != "ascii":
            return _read_ply_meshio(path, name)
        elements = []  # (name, count, [property lines])
        for ln in header:
            words = ln.split()
            if words and words[0] == "element":
                elements.append((words[1], int(words[2]), []))
            elif words and words[0] == "property":
                if not elements:
                    raise ValueError("property before any element")
                elements[-1][2].append(words)
        body = raw[end:].decode("ascii").splitlines()[1:]
        rows = [ln.split() for ln in body if ln.strip()]
        vertices = triangles = None
        at = 0
        for element, count, props in elements:
            block = rows[at:at + count]
            if len(block) < count:
                raise ValueError(f"element '{element}' has {len(block)} of {count} rows")
            at += count
            if element == "vertex":
                names = [p[-1] for p in props]
                if names[:3] != ["x", "y", "z"]:
                    raise ValueError(f"vertex properties must start with x y z, got {names}")
                vertices = _parse_vertices(block)
            elif element == "face":
                triangles = _parse_triangles(block)
        if vertices is None or triangles is None:
            raise ValueError("needs a 'vertex' and a 'face' element")
    return _build(path, vertices, triangles, name)


def _read_ply_meshio(path: Path, name: str | None) -> Mesh:
    import meshio  # only for binary PLY; keeps import time low otherwise

    try:
        data = meshio.read(path, file_format="ply")
        triangles = np.concatenate([c.data for c in data.cells if c.type == "triangle"])
        if sum(len(c.data) for c in data.cells) != len(triangles):
            raise ValueError("only triangle faces are supported")
    except Exception as err:  # meshio raises assorted types; report them in one line
        message = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise MeshError(f"{path}: malformed PLY file: {message}") from None
    return _build(path, np.asarray(data.points, dtype=np.float64), triangles, name)


# --------------------------------------------------------------------------- dispatch
_READERS = {".off": read_off, ".ply": read_ply}
_WRITERS = {".off": write_off, ".ply": write_ply}


def read_mesh(path: PathLike, name: str | None = None) -> Mesh:
    """Read an OFF or PLY file, chosen by the suffix."""
    reader = _READERS.get(Path(path).suffix.lower())
    if reader is None:
        raise MeshError(f"{path}: unknown mesh format (use .off or .ply)")
    return reader(path, name)


def write_mesh(path: PathLike, mesh: Mesh) -> None:
    """Write an OFF or PLY file, chosen by the suffix."""
    writer = _WRITERS.get(Path(path).suffix.lower())
    if writer is None:
        raise MeshError(f"{path}: unknown mesh format (use .off or .ply)")
    writer(path, mesh)


def _build(path: Path, vertices: np.ndarray, triangles: np.ndarray, name: str | None) -> Mesh:
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MeshError(f"{path}: vertices must have 3 coordinates each")
    try:
        return Mesh(vertices, triangles, name=path.stem if name is None else name)
    except MeshError as err:
        raise MeshError(f"{path}: {err}") from None
