"""Measuring equilibria: strains of a sheet, line fits, and the mirror-buckled shell.

* :func:`sheet_strains`: the strain of a stretched or sheared sheet (SI S3.1), from the
  affine map fitted to its interior (:func:`affine_fit`, its rotation-free part by
  :func:`biot_strain`) and from the mean positions of its sides.
* :func:`cylinder_strains`: axial, hoop and cap-to-cap strains of a GV shape in its own
  principal-axis frame (S74, S75), on the vertex groups of :func:`gv_strain_groups`.
* :func:`fit_line`, :func:`fit_proportional`: least-squares slopes with standard
  errors (moduli from force-strain or pressure-volume data: S65, S71, S74-S78).
* :func:`mirror_buckled`: Pogorelov's mirror-buckled shape, a start for the
  post-buckled state of a pressurised shell (:mod:`dpdjax.mechanics.volume_path`).

NumPy in, NumPy out: host post-processing, nothing here is traced.
"""

from __future__ import annotations

import numpy as np

from ..geometry import enclosed_volume
from ..mesh.core import Mesh

__all__ = ["mirror_buckled", "affine_fit", "biot_strain", "fit_line", "fit_proportional",
           "sheet_strains", "cylinder_strains", "gv_strain_groups"]


def mirror_buckled(positions, triangles, axis, volume, centre=None) -> np.ndarray:
    """Pogorelov's mirror-buckled shape of a closed convex shell at a given volume.

    The vertices beyond a plane normal to ``axis`` are reflected through it (an
    isometry of the cap: no stretching, the bending all at the rim), the plane placed
    by bisection so that the enclosed volume is ``volume``. A start for the
    post-buckled state of a pressurised sphere (a dimple around ``axis``), reached from
    it in a few Newton steps, where a push along the unstable mode snaps through in
    tens (:func:`~dpdjax.mechanics.volume_path.volume_continuation`,
    ``post_buckling_starts``).

    Args:
      positions: ``[n, 3]`` the shell (e.g. the stress-free sphere: then the whole
        volume change goes into the dimple).
      triangles: ``[t, 3]`` its triangles.
      axis: 3-vector, the dimple's direction from ``centre``.
      volume: the target volume, below the shell's.
      centre: the origin of the planes (default the centroid).

    Returns:
      ``[n, 3]`` positions.
    """
    x = np.asarray(positions, dtype=np.float64)
    triangles = np.asarray(triangles)
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    centre = x.mean(axis=0) if centre is None else np.asarray(centre, dtype=np.float64)
    height = (x - centre) @ axis

    def mirrored(level):
        beyond = height > level
        out = x.copy()
        out[beyond] -= 2.0 * (height[beyond] - level)[:, None] * axis
        return out

    def enclosed(level):
        return float(enclosed_volume(mirrored(level), triangles))

    lo, hi = 0.0, float(height.max())
    if not enclosed(lo) <= volume <= enclosed(hi):
        raise ValueError(f"volume {volume:g} not between {enclosed(lo):g} (half mirrored) "
                         f"and {enclosed(hi):g} (the shell)")
    for _ in range(60):          # to ~1e-18 of the height: the volume to round-off
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if enclosed(mid) > volume else (mid, hi)
    return mirrored(0.5 * (lo + hi))


def affine_fit(reference, positions, mask=None, dims: int = 2):
    """Least-squares affine map ``x = F X + t`` over the vertices ``mask``.

    Used to measure the (bulk) strain of a sheet: ``eps = (F + F^T)/2 - 1`` (small
    strain), the shear ``gamma = F_xy + F_yx``.

    Args:
      reference: ``[n, 3]`` reference positions X.
      positions: ``[n, 3]`` deformed positions x.
      mask: bool ``[n]`` or index array of the vertices to fit (default all).
      dims: fit the first ``dims`` coordinates (2 for a sheet in the xy-plane).

    Returns:
      ``(F [dims, dims], t [dims])``.
    """
    X = np.asarray(reference, dtype=np.float64)[:, :dims]
    x = np.asarray(positions, dtype=np.float64)[:, :dims]
    if mask is not None:
        X, x = X[mask], x[mask]
    design = np.concatenate([X, np.ones((len(X), 1))], axis=1)
    coef, *_ = np.linalg.lstsq(design, x, rcond=None)
    return coef[:dims].T, coef[dims]


def biot_strain(gradient) -> np.ndarray:
    """Small-rotation-free strain ``U - 1`` of a deformation gradient ``F = R U``
    (polar decomposition): a rigid rotation of the measured region does not enter."""
    f = np.asarray(gradient, dtype=np.float64)
    values, vectors = np.linalg.eigh(f.T @ f)
    return vectors @ np.diag(np.sqrt(values)) @ vectors.T - np.eye(len(f))


def fit_line(x, y):
    """Least-squares ``y = a + b x``: ``(slope, intercept, slope_stderr)``."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    design = np.stack([np.ones_like(x), x], axis=1)
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    resid = y - design @ coef
    dof = max(len(x) - 2, 1)
    cov = np.linalg.inv(design.T @ design) * float(resid @ resid) / dof
    return float(coef[1]), float(coef[0]), float(np.sqrt(cov[1, 1]))


def fit_proportional(x, y):
    """Least-squares ``y = b x`` through the origin: ``(slope, slope_stderr)``.

    The standard error is that of the slope from the scatter of the residuals
    (``sqrt(sum r^2 / (k - 1) / sum x^2)``), 0 for a single point.
    """
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    slope = float(x @ y / (x @ x))
    if len(x) < 2:
        return slope, 0.0
    resid = y - slope * x
    return slope, float(np.sqrt(resid @ resid / (len(x) - 1) / (x @ x)))


def sheet_strains(mesh: Mesh, positions, *, bulk_margin: float = 0.2) -> dict:
    """Strain of a stretched or sheared sheet, measured two ways (SI S3.1).

    * ``"bulk"``: the Biot strain ``U - 1`` of the affine map fitted to the vertices
      farther than ``bulk_margin`` x the side length from every side (the interior,
      away from boundary effects); a rigid rotation drops out.
    * ``"boundary"``: from the mean positions of the sides, ``eps_xx = <x>_right -
      <x>_left`` over the reference distance (and ``eps_yy`` from top/bottom); the
      engineering strain of the whole sheet.

    With the consistent edge loads of :func:`edge_traction_forces` the CST sheet is in
    a uniform state and the two agree; with loads concentrated differently they
    differ, and the bulk value is the material's response to the mean stress.

    Args:
      mesh: a :func:`~dpdjax.mesh.sheet` mesh (groups left/right/bottom/top) at the
        reference positions.
      positions: ``[n, 3]`` deformed positions.

    Returns:
      ``{"bulk": [2, 2] strain, "boundary": (eps_xx, eps_yy), "rotation": angle}``.
    """
    X = mesh.vertices
    x = np.asarray(positions, dtype=np.float64)
    lo, hi = X[:, :2].min(axis=0), X[:, :2].max(axis=0)
    size = hi - lo
    bulk = np.all((X[:, :2] > lo + bulk_margin * size) & (X[:, :2] < hi - bulk_margin * size),
                  axis=1)
    grad, _ = affine_fit(X, x, bulk)
    g = mesh.groups

    def span(axis, a, b):
        return (x[g[b], axis].mean() - x[g[a], axis].mean()) / (
            X[g[b], axis].mean() - X[g[a], axis].mean()) - 1.0

    rotation = float(np.arctan2(grad[1, 0] - grad[0, 1], grad[0, 0] + grad[1, 1]))
    return {"bulk": biot_strain(grad), "boundary": (span(0, "left", "right"),
                                                   span(1, "bottom", "top")),
            "rotation": rotation, "bulk_vertices": int(bulk.sum())}


def gv_strain_groups(mesh: Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The vertex groups of :func:`cylinder_strains` on a GV mesh (axis z, centred).

    Returns:
      ``(middle, top, bottom, tips)``: the cylinder vertices of the middle half
      (``|z| < H_cyl / 4``, away from the cones' end effects), the two cap groups and
      the two tip vertices (bottom, top).
    """
    X = mesh.vertices
    cyl = np.zeros(mesh.n_vertices, bool)
    cyl[mesh.groups["cylinder"]] = True
    half = (X[cyl, 2].max() - X[cyl, 2].min()) / 2.0
    middle = np.flatnonzero(cyl & (np.abs(X[:, 2]) < half / 2.0))
    return (middle, np.asarray(mesh.groups["cap_top"]),
            np.asarray(mesh.groups["cap_bottom"]), np.asarray(mesh.groups["tips"]))


def cylinder_strains(reference, vertices, middle, top, bottom, tips) -> dict:
    """Strains of a GV shape in its own principal-axis frame (rotation-invariant).

    ``eps_zz``: slope - 1 of the axial coordinate of the middle-cylinder vertices vs
    their rest z (least squares); ``eps_phiphi``: their mean radius ratio - 1 (S74,
    S75); ``pole``: cap-centroid distance ratio - 1; ``tips``: tip-to-tip distance
    ratio - 1.

    Args:
      reference: ``[n, 3]`` rest mesh (axis z, centred).
      vertices: ``[n, 3]`` unwrapped current vertices.
      middle, top, bottom: vertex index arrays; tips: the two tip vertices (bottom, top)
        (:func:`gv_strain_groups`).
    """
    x = np.asarray(vertices, float)
    centre = x.mean(0)
    _, _, vt = np.linalg.svd(x - centre, full_matrices=False)
    axis = vt[0] * np.sign(vt[0] @ (x[tips[1]] - x[tips[0]]))
    z = (x - centre) @ axis
    radial = np.linalg.norm((x - centre) - z[:, None] * axis, axis=1)
    X = np.asarray(reference, float)
    slope = np.polyfit(X[middle, 2], z[middle], 1)[0]
    r0 = np.hypot(X[middle, 0], X[middle, 1])
    pole0 = X[top, 2].mean() - X[bottom, 2].mean()
    return {"eps_zz": float(slope - 1.0),
            "eps_phiphi": float(np.mean(radial[middle] / r0) - 1.0),
            "pole": float((z[top].mean() - z[bottom].mean()) / pole0 - 1.0),
            "tips": float((z[tips[1]] - z[tips[0]]) / (X[tips[1], 2] - X[tips[0], 2]) - 1.0)}
