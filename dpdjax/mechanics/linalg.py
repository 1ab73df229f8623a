"""Sparse Hessians of mesh energies, their low-rank updates, eigenpairs and inertia.

Linear algebra on the ``[3n, 3n]`` Hessian of an energy that is a sum over triangles
and dihedrals; used by the quasi-static solver (:mod:`dpdjax.mechanics.solve`) and by
the vibration modes (:mod:`dpdjax.eigenmodes`). It knows nothing of loads or solvers.

* Sparse Hessian (:func:`sparse_hessian`): the exact Hessian from a few Hessian-vector
  products, one per colour and component of a distance-2 colouring of the mesh graph
  (:func:`hessian_pattern`): two vertices of one colour share no neighbour, so one
  product recovers all their columns. Vertices coupled to every vertex (the GV cone
  tips when the orthotropic axis follows them, S55) get their columns by unit products.
* Global terms (:class:`LowRankHessian`). A term ``phi(G(x))`` of a global sum over
  triangles ``G`` (the enclosed volume, the total area) has a dense Hessian,
  ``phi'(G) d2G + phi''(G) g g^T``: the first part is local and comes from the
  coloured products, the second is rank one. Solves use the sparse LU of the local
  part and the Woodbury identity; eigenvalues and inertia account for the update
  exactly.
* Eigenpairs (:func:`lowest_eigenpairs`): shift-invert Lanczos on the sparse Hessian,
  after moving the target below the spectrum when the inertia shows eigenvalues under
  it. The shells of Table S3 are stiff in-plane and soft in bending (condition numbers
  1e6-1e8), which is why direct (LU) solves beat Krylov methods here.
* Inertia (:func:`negative_eigenvalue_count`): the number of negative eigenvalues,
  exactly, from an LDL^T factorisation (Sylvester's law of inertia).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg

__all__ = [
    "HessianPattern", "hessian_pattern", "membrane_pattern", "hessian_products",
    "sparse_hessian", "LowRankHessian", "lowest_eigenpairs", "negative_eigenvalue_count",
    "rigid_body_modes",
]

_SHIFT_SEARCH_STEPS = 30
"""Shift-invert targets tried below the spectrum (each x4 further: up to 4^30 the scale)."""
_EIGEN_SHIFT = 1e-4
"""Shift-invert target for the lowest eigenvalue: -1e-4 x the median |diagonal| of H,
below the soft (bending) part of the spectrum and far from the stiff in-plane part,
so the Lanczos iteration returns the lowest eigenvalues, negative ones included."""


# --------------------------------------------------------------------------- rigid modes
def rigid_body_modes(positions) -> np.ndarray:
    """Orthonormal ``[3n, 6]`` basis of the rigid motions (3 translations, 3 rotations
    about the centroid) of the vertex set ``positions`` (``[n, 3]``)."""
    x = np.asarray(positions, dtype=np.float64)
    rel = x - x.mean(axis=0)
    n = len(x)
    modes = np.zeros((n, 3, 6))
    for k in range(3):
        modes[:, k, k] = 1.0
        e = np.zeros(3)
        e[k] = 1.0
        modes[:, :, 3 + k] = np.cross(e, rel)
    q, _ = np.linalg.qr(modes.reshape(3 * n, 6))
    return q


# --------------------------------------------------------------------------- sparse Hessian
@dataclasses.dataclass(frozen=True, eq=False)
class HessianPattern:
    """Sparsity of the Hessian of a mesh energy and the colouring that recovers it.

    Attributes:
      n_vertices: n.
      rows, cols: vertex pairs ``(i, j)`` (both orders, diagonal included) that share a
        triangle or a dihedral: the only non-zero 3x3 blocks, except those in the rows
        and columns of ``dense``.
      colour: ``[n]`` colour of each vertex (-1 for dense vertices); two vertices of the
        same colour share no neighbour, so one product ``H v_c`` per colour and
        component recovers all their columns (distance-2 colouring).
      dense: vertices coupled to every vertex (the GV cone tips when the anisotropy
        axis follows them, S55); their columns are computed by unit products.
    """

    n_vertices: int
    rows: np.ndarray
    cols: np.ndarray
    colour: np.ndarray
    dense: np.ndarray

    @property
    def n_colours(self) -> int:
        return int(self.colour.max(initial=-1)) + 1

    def seeds(self) -> np.ndarray:
        """``[3 (n_colours + n_dense), 3n]`` probe vectors."""
        n = self.n_vertices
        groups = [np.flatnonzero(self.colour == c) for c in range(self.n_colours)]
        out = []
        for members in groups + [[d] for d in self.dense]:
            for k in range(3):
                v = np.zeros((n, 3))
                v[members, k] = 1.0
                out.append(v.reshape(-1))
        return np.asarray(out).reshape(-1, 3 * n)

    def assemble(self, products: np.ndarray) -> scipy.sparse.csr_matrix:
        """The ``[3n, 3n]`` sparse Hessian from the products ``H @ seeds().T``.

        Args:
          products: ``[n_seeds, 3n]``, row ``s`` is ``H @ seeds()[s]``.
        """
        n = self.n_vertices
        prod = np.asarray(products).reshape(-1, n, 3)
        keep = (self.colour[self.rows] >= 0) & (self.colour[self.cols] >= 0)
        i, j = self.rows[keep], self.cols[keep]
        # block (i, j)[a, b] = (H v_{colour(j), b})[3 i + a]
        blocks = prod[3 * self.colour[j][:, None] + np.arange(3)[None, :], i[:, None], :]
        blocks = np.transpose(blocks, (0, 2, 1))  # [pair, a, b]
        r = (3 * i[:, None, None] + np.arange(3)[None, :, None]).repeat(3, axis=2)
        c = (3 * j[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1)
        data, rr, cc = [blocks.ravel()], [r.ravel()], [c.ravel()]
        offset = 3 * self.n_colours
        is_dense = np.zeros(n, dtype=bool)
        is_dense[self.dense] = True
        light = np.flatnonzero(~np.repeat(is_dense, 3))  # flat DOFs of non-dense vertices
        for s, d in enumerate(self.dense):
            for b in range(3):
                column = prod[offset + 3 * s + b].reshape(-1)   # H[:, 3 d + b]
                data += [column, column[light]]                  # the column; the row
                rr += [np.arange(3 * n), np.full(len(light), 3 * d + b)]
                cc += [np.full(3 * n, 3 * d + b), light]
        h = scipy.sparse.coo_matrix((np.concatenate(data), (np.concatenate(rr),
                                     np.concatenate(cc))), shape=(3 * n, 3 * n)).tocsr()
        h.sum_duplicates()
        return h


def hessian_pattern(triangles, dihedrals, n_vertices: int,
                    dense: Sequence[int] = ()) -> HessianPattern:
    """Build the :class:`HessianPattern` of an energy of triangles and dihedrals."""
    blocks = [np.asarray(triangles, dtype=np.int64)]
    if len(dihedrals):
        blocks.append(np.asarray(dihedrals, dtype=np.int64))
    rows, cols = [], []
    for cells in blocks:
        k = cells.shape[1]
        rows.append(np.repeat(cells, k, axis=1).ravel())
        cols.append(np.tile(cells, (1, k)).ravel())
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    key = np.unique(rows * n_vertices + cols)
    rows, cols = key // n_vertices, key % n_vertices
    dense = np.asarray(sorted(set(int(d) for d in dense)), dtype=np.int64)
    is_dense = np.zeros(n_vertices, dtype=bool)
    is_dense[dense] = True
    # Distance-2 greedy colouring of the non-dense vertices.
    keep = ~is_dense[rows] & ~is_dense[cols]
    graph = scipy.sparse.coo_matrix((np.ones(keep.sum()), (rows[keep], cols[keep])),
                                    shape=(n_vertices, n_vertices)).tocsr()
    two = (graph @ graph).tocsr()
    colour = -np.ones(n_vertices, dtype=np.int64)
    for v in np.flatnonzero(~is_dense):
        near = two.indices[two.indptr[v]:two.indptr[v + 1]]
        used = set(colour[near][colour[near] >= 0].tolist())
        c = 0
        while c in used:
            c += 1
        colour[v] = c
    return HessianPattern(n_vertices, rows, cols, colour, dense)


def membrane_pattern(mesh, ref, model) -> HessianPattern:
    """The :class:`HessianPattern` of the membrane energy of ``mesh`` (a
    :class:`~dpdjax.mesh.Mesh`): its triangles and dihedrals, and the cone tips as dense
    vertices when the orthotropic axis follows them (``ref.axis_vertices``, S55)."""
    dense = ref.axis_vertices if (model.elasticity == "orthotropic"
                                  and ref.axis_vertices is not None) else ()
    return hessian_pattern(mesh.triangles, mesh.dihedrals, mesh.n_vertices, dense)


def hessian_products(grad: Callable) -> Callable:
    """``(y, seeds [s, 3n], *args) -> [s, 3n]``: the products of the Hessian at ``y`` (the
    Jacobian of ``grad(y, *args)``) with each seed, by forward-over-reverse.

    ``lax.map``, not ``vmap``: XLA's CPU scatter-add of a vmapped gradient is ~5x slower
    per product than a loop of single products (measured, jax 0.12).
    """
    def batch(y, seeds, *args):
        return jax.lax.map(lambda s: jax.jvp(lambda z: grad(z, *args), (y,), (s,))[1],
                           seeds)

    return batch


def sparse_hessian(hvp_batch: Callable, x, pattern: HessianPattern):
    """Sparse ``[3n, 3n]`` Hessian from batched Hessian-vector products.

    Args:
      hvp_batch: ``(x, seeds [s, 3n]) -> [s, 3n]``, the products ``H(x) seeds[s]``.
      x: the point (any shape the products accept).
      pattern: from :func:`hessian_pattern`.
    """
    return pattern.assemble(np.asarray(hvp_batch(x, jnp.asarray(pattern.seeds()))))


# --------------------------------------------------------------------------- low rank
@dataclasses.dataclass(frozen=True, eq=False)
class LowRankHessian:
    """A Hessian ``H = local + U diag(w) U^T``: sparse local part plus a low-rank update.

    A term ``phi(G(x))`` of a global scalar ``G`` that is a sum over triangles (the
    enclosed volume, the total area) has the Hessian ``phi'(G) d2G + phi''(G) g g^T``
    (``g = dG/dx``): the first part couples only vertices of a triangle (it goes into
    ``local``, recovered by the colouring), the second is rank one and dense. Solves
    use a sparse LU of ``local`` and the Woodbury identity.

    Attributes:
      local: ``[m, m]`` sparse local part.
      vectors: ``[m, r]`` the ``g`` of each global term (columns).
      weights: ``[r]`` their ``phi''`` (:meth:`Problem.hessian_operator` drops the
        zero ones: a pressure alone, linear in V, has no rank-one part).
    """

    local: scipy.sparse.csr_matrix
    vectors: np.ndarray
    weights: np.ndarray

    @property
    def shape(self) -> tuple:
        return self.local.shape

    @property
    def rank(self) -> int:
        return len(self.weights)

    def __matmul__(self, v):
        v = np.asarray(v)
        out = self.local @ v
        if self.rank:
            w = self.weights if v.ndim == 1 else self.weights[:, None]
            out = out + self.vectors @ (w * (self.vectors.T @ v))
        return out

    def diagonal(self) -> np.ndarray:
        return self.local.diagonal() + (self.vectors**2) @ self.weights

    def toarray(self) -> np.ndarray:
        """Dense ``[m, m]`` (tests and small problems only)."""
        return self.local.toarray() + (self.vectors * self.weights) @ self.vectors.T

    def shifted(self, shift: float) -> "LowRankHessian":
        """``H + shift I`` (the Levenberg shift acts on the local part)."""
        eye = scipy.sparse.identity(self.shape[0], format="csr")
        return LowRankHessian((self.local + shift * eye).tocsr(), self.vectors, self.weights)

    def factor(self) -> Callable:
        """``b -> H^-1 b`` (``b`` ``[m]`` or ``[m, k]``): sparse LU of ``local`` and the
        Woodbury identity ``H^-1 = A^-1 - Z (I + W U^T Z)^-1 W U^T A^-1`` (``A`` the
        local part, ``Z = A^-1 U``, ``W = diag(w)``; no ``W^-1``, so a stiff or a zero
        weight is harmless), then one step of iterative refinement with the exact
        product: the capacitance solve loses ~cond(capacitance) x eps, which one
        refinement recovers. Raises RuntimeError if ``local`` is singular.

        ``local`` must be non-singular; near a bifurcation of the local part (its
        eigenvalue through zero while ``H`` stays regular) the Woodbury form loses
        accuracy as 1/|that eigenvalue|, which Newton's iteration absorbs.
        """
        with warnings.catch_warnings():
            warnings.simplefilter("error", scipy.sparse.linalg.MatrixRankWarning)
            lu = scipy.sparse.linalg.splu(self.local.tocsc())
        if not self.rank:
            return lu.solve
        u, w = self.vectors, self.weights
        z = lu.solve(u)
        capacitance = np.eye(self.rank) + w[:, None] * (u.T @ z)

        def once(b):
            y = lu.solve(b)
            wy = (w * (u.T @ y)) if b.ndim == 1 else w[:, None] * (u.T @ y)
            return y - z @ np.linalg.solve(capacitance, wy)

        def solve(b):
            b = np.asarray(b, dtype=np.float64)
            x = once(b)
            return x + once(b - self @ x)

        return solve


# --------------------------------------------------------------------------- spectrum
def lowest_eigenpairs(matrix, k: int = 1, mass=None, *, shift: float | None = None):
    """The ``k`` lowest eigenpairs of a sparse symmetric matrix (shift-invert Lanczos).

    Shift-invert returns the eigenvalues *nearest* the target, which are the lowest only
    if none lies below it: without a mass matrix the target is first moved below the
    bottom of the spectrum when :func:`negative_eigenvalue_count` (exact, by inertia)
    finds eigenvalues under it (deep in an unstable state, a cluster of buckling modes
    far below zero while a stable mode sits nearer the default target).

    Args:
      matrix: ``[m, m]`` sparse symmetric (e.g. a Hessian on the free DOFs), or a
        :class:`LowRankHessian` (shift-invert through its Woodbury solve).
      k: number of eigenpairs.
      mass: optional ``[m]`` positive diagonal mass: solves ``K v = w M v``.
      shift: the shift-invert target (default ``-_EIGEN_SHIFT`` x median |diag|).

    Returns:
      ``(values [k] ascending, vectors [m, k])``.
    """
    if isinstance(matrix, LowRankHessian) and not matrix.rank:
        matrix = matrix.local
    if isinstance(matrix, LowRankHessian):
        if mass is not None:
            raise NotImplementedError("a mass matrix with a low-rank Hessian")
        local = matrix.local
    else:
        matrix = scipy.sparse.csc_matrix(matrix)
        if mass is not None:
            scale = scipy.sparse.diags(1.0 / np.sqrt(np.asarray(mass, dtype=np.float64)))
            matrix = (scale @ matrix @ scale).tocsc()
        local = matrix
    size = matrix.shape[0]
    if shift is None:
        shift = -_EIGEN_SHIFT * float(np.median(np.abs(local.diagonal())))
    if size <= max(3 * k + 2, 200):
        values, vectors = scipy.linalg.eigh(matrix.toarray())
        values, vectors = values[:k], vectors[:, :k]
    else:
        if mass is None:
            shift = _shift_below_spectrum(matrix, shift)
        rng = np.random.default_rng(0)  # a fixed start vector: reproducible runs
        start = rng.standard_normal(size)
        if isinstance(matrix, LowRankHessian):
            inverse = matrix.shifted(-shift).factor()
            op = scipy.sparse.linalg.LinearOperator((size, size), dtype=np.float64,
                                                    matvec=lambda v: matrix @ v)
            op_inv = scipy.sparse.linalg.LinearOperator((size, size), matvec=inverse,
                                                        dtype=np.float64)
            values, vectors = scipy.sparse.linalg.eigsh(op, k=k, sigma=shift, which="LM",
                                                        OPinv=op_inv, v0=start)
        else:
            values, vectors = scipy.sparse.linalg.eigsh(matrix, k=k, sigma=shift,
                                                        which="LM", v0=start)
        order = np.argsort(values)
        values, vectors = values[order], vectors[:, order]
    if mass is not None:
        vectors = vectors / np.sqrt(np.asarray(mass))[:, None]
    return values, vectors


def _shift_below_spectrum(matrix, shift: float) -> float:
    """``shift`` if no eigenvalue lies below it, else a target below the lowest one
    (within a factor ~4 of its distance, so shift-invert still converges fast)."""
    if negative_eigenvalue_count(matrix, shift) == 0:
        return shift
    step = abs(shift) or 1.0
    for _ in range(_SHIFT_SEARCH_STEPS):
        step *= 4.0
        if negative_eigenvalue_count(matrix, shift - step) == 0:
            return shift - step
    raise RuntimeError("could not find a shift below the spectrum")


def negative_eigenvalue_count(matrix, shift: float = 0.0) -> int:
    """Number of eigenvalues below ``shift`` of a sparse symmetric matrix or a
    :class:`LowRankHessian`, exactly (Sylvester's law of inertia).

    ``A - shift I`` is factored as ``P (A - shift I) P^T = L D L^T`` by SuperLU with a
    symmetric ordering and no pivoting (the signs of ``D`` are the inertia; a pivot
    breakdown, very unlikely at a generic shift, is retried at a shift moved by 1e-10
    of the diagonal). For ``A + U W U^T`` the bordered matrix
    ``[[A, U], [U^T, -W^-1]]`` has two Schur complements, giving
    ``neg(A + U W U^T) = neg(A) + neg(-W^-1 - U^T A^-1 U) - neg(-W^-1)``.
    """
    local = matrix.local if isinstance(matrix, LowRankHessian) else scipy.sparse.csc_matrix(
        matrix)
    eye = scipy.sparse.identity(local.shape[0], format="csc")
    scale = float(np.max(np.abs(local.diagonal()), initial=1.0))
    for attempt in range(3):
        sigma = shift - attempt * 1e-10 * scale
        try:
            lu = scipy.sparse.linalg.splu((local - sigma * eye).tocsc(),
                                          permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                          options={"SymmetricMode": True})
        except RuntimeError:
            continue
        if not np.array_equal(lu.perm_r, lu.perm_c):
            raise RuntimeError("SuperLU pivoted off the diagonal: no inertia")
        count = int(np.sum(lu.U.diagonal() < 0))
        if isinstance(matrix, LowRankHessian) and matrix.rank:
            u, w = matrix.vectors, matrix.weights
            schur = -np.diag(1.0 / w) - u.T @ lu.solve(u)
            count += int(np.sum(np.linalg.eigvalsh(schur) < 0)) - int(np.sum(w > 0))
        return count
    raise RuntimeError("singular matrix at the shift: no inertia")
