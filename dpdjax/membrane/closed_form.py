"""Hand-derived ("closed-form") membrane forces, S39-S63: the check on the autodiff forces.

Nothing here calls ``jax.grad``: every force is written out from the SI's derivative
formulas, evaluated per triangle (or per adjacent pair) as vector expressions and
scatter-added onto the vertices. It serves two purposes: an independent reference that
:func:`dpdjax.membrane.energy.membrane_forces` is tested against (``tests/
test_closed_form.py``), and a speed baseline for it (``experiments/bench_membrane.py``).

Terms (same flags as :class:`~dpdjax.membrane.energy.MembraneModel`):

* isotropic S9 (:func:`lim_forces`): chain rule through ``dU/da, dU/db, dU/dc`` with
  ``alpha = a c - 1``, ``beta = (a^2 + b^2 + c^2)/(2 a c) - 1`` (S10, S35) and the
  derivatives of a, b, c of S41-S49 (corrected, below); nonlinear a3, a4, b1, b2 included;
* orthotropic addition of S14 (:func:`anisotropic_forces`): S39 through the right
  Cauchy invariants ``I3^C, I4^C`` of S50-S54 with the axis components ``(m_x, m_y)``
  of S55-S59 *held fixed*. That is what S39 means, so it always reproduces
  ``MembraneModel(elasticity="orthotropic", hold_axis=True)``; there is no closed form
  of the exact-axis gradient here (``closed_form_forces`` ignores ``hold_axis``);
* Kantor bending S33 (:func:`kantor_forces`): S60-S63 (corrected, below) with the SI's
  sign rule for ``sin(theta)``;
* the global area and volume penalties (:func:`area_penalty_forces`,
  :func:`volume_penalty_forces`), with dA/dx of S40 and dV/dx of the signed volume.

Corrections to the printed SI (each decided by central finite differences of the
energy; the numbers are reproduced by ``tests/test_closed_form.py::
test_printed_si_derivatives_are_wrong``; xi_ij = x_j - x_i, triangle (x1, x2, x3)):

1. **S45** (db/dx2). Printed: the last two terms multiply ``xi_13``,
   ``(1/sin phi0)(xi_13/(l l0') - (xi_12.xi_13)/(l^3 l0') xi_13 - cos phi0/(l l0) xi_13)``.
   Correct: they multiply ``xi_12`` (they come from d l / d x2 = xi_12 / l),
   ``(1/sin phi0)(xi_13/(l l0') - (xi_12.xi_13)/(l^3 l0') xi_12 - cos phi0/(l l0) xi_12)``.
   The printed form also violates translation invariance (db/dx1 + db/dx2 + db/dx3 != 0).
2. **S48** (dc/dx2). Printed ``+ n* x xi_13 / (2 A l l0' sin phi0)``; correct
   ``- n* x xi_13 / (2 A l l0' sin phi0)`` (= n* x xi_31 / ...), because
   dA/dx2 = -n* x xi_13/(4A). Again the printed dc/dx1 + dc/dx2 + dc/dx3 =
   n* x xi_13 / (A l l0' sin phi0) != 0.
3. **S63** (f4). Printed ``b11 xi x xi_31 + b12 zeta x xi_31``; x4 is not a vertex of
   triangle one, so xi cannot carry b11 there. Correct ``b12 xi x xi_31 + b22 zeta x
   xi_31`` (the only form with f1 + f2 + f3 + f4 = 0).
4. **beta_b of S60-S63**. With the printed b11 = -beta_b cos(theta)/|xi|^2,
   b12 = beta_b/(|xi||zeta|), b22 = -beta_b cos(theta)/|zeta|^2, the printed
   ``beta_b = kappa_b (sin theta cos theta0 - cos theta sin theta0) = kappa_b
   sin(theta - theta0)`` gives ``-sin(theta)`` times the true force: wrong sign and a
   missing ``1/sin(theta)`` (dU = -(dU/dtheta) dcos(theta) / sin(theta)). Correct:
   ``beta_b = -kappa_b sin(theta - theta0) / sin(theta)
   = kappa_b (cos(theta) sin(theta0)/sin(theta) - cos(theta0))``, with the signed
   sin(theta) of the SI's sign rule. (For theta0 = 0 this is just -kappa_b.)

Checked and found correct as printed: S38 (a, b, c), S40 (dA/dx1), S41-S44, S46, S47,
S49, S50-S54 (including every coefficient of S53), S39's combination
``2 (mu_L - mu) dI3 + c I4 dI4``, the sign rule ``(xi - zeta) . xi_24 > 0`` (it agrees
with the smooth signed sine of :func:`dpdjax.membrane.reference.dihedral_angles`).

Numerics. |sin(theta)| is taken as ``|xi x zeta| / (|xi||zeta|)`` rather than the SI's
``sqrt(1 - cos^2 theta)`` (same value; no cancellation for nearly flat pairs). The
``cos(theta) sin(theta0)/sin(theta)`` part of beta_b is 0/0 for a flat pair with a
nonzero spontaneous angle (dcos/dx vanishes there too, the force itself is finite):
pairs with ``sin(theta0) = 0`` exactly (flat references) skip that term, others are
assumed not flat (true of every mesh here); the autodiff form has no such limitation.
More generally S60-S63 compute ``dcos(theta)/dx``, which is O(sin theta), and divide
by sin(theta): the relative error grows like eps / |sin theta|. On the randomly
deformed 2,562-vertex icosphere and default GV (min |sin theta| ~ 1e-6) the float32
closed-form bending force is off by 1e-4 and 7e-4 (relative L2 vs float64) where the
autodiff one is off by 5e-6; in float64 the same effect gives 1e-13 to 1e-12.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .energy import MembraneModel
from .reference import MembraneParams, Reference

__all__ = ["closed_form_forces", "lim_forces", "anisotropic_forces", "elastic_forces",
           "kantor_forces", "area_penalty_forces", "volume_penalty_forces",
           "deformation_gradient_derivatives", "held_axis_components"]


# ----------------------------------------------------------------------------- helpers
def _dot(u, v):
    return jnp.sum(u * v, axis=-1)


def _col(s):
    """``[t]`` -> ``[t, 1]`` for broadcasting against ``[t, 3]``."""
    return s[..., None]


def _scatter(n: int, indices, vertex_forces):
    """Sum per-element forces ``[e, k, 3]`` on the vertices ``indices [e, k]`` -> ``[n, 3]``."""
    return jax.ops.segment_sum(vertex_forces.reshape(-1, 3), indices.reshape(-1),
                               num_segments=n)


def _triangle_vectors(positions, triangles):
    x1, x2, x3 = (positions[triangles[:, k]] for k in range(3))
    xi12, xi13 = x2 - x1, x3 - x1
    normal = jnp.cross(xi12, xi13)                       # n* (inward), |n*| = 2A
    return xi12, xi13, normal


# ------------------------------------------------------------------- S38, S40-S49
def deformation_gradient_derivatives(positions, ref: Reference):
    """a, b, c of S38 and their gradients w.r.t. x1, x2, x3 (S41-S49, corrected).

    Returns:
      ``(a, b, c, da, db, dc)``: a, b, c ``[t]``; da, db, dc ``[t, 3, 3]``, index
      ``[triangle, vertex k of (x1, x2, x3), xyz]``.
    """
    xi12, xi13, normal = _triangle_vectors(positions, ref.triangles)
    xi23 = xi13 - xi12
    l = jnp.linalg.norm(xi12, axis=-1)
    area = 0.5 * jnp.linalg.norm(normal, axis=-1)
    l0, l0p = ref.edge_length, ref.edge_length_prime
    cos0, sin0 = ref.cos_angle, ref.sin_angle
    dot = _dot(xi12, xi13)

    a = l / l0                                                         # S38
    b = (dot / (l * l0p) - a * cos0) / sin0
    c = 2.0 * area / (l * l0p * sin0)

    da2 = xi12 / _col(l * l0)                                          # S42
    da = jnp.stack([-da2, da2, jnp.zeros_like(da2)], axis=1)           # S41, S43

    db1 = (-xi13 / _col(l * l0p) - xi12 / _col(l * l0p)               # S44
           + _col(dot / (l**3 * l0p)) * xi12 + _col(cos0 / (l * l0)) * xi12) / _col(sin0)
    db2 = (xi13 / _col(l * l0p)                                        # S45 (corrected)
           - _col(dot / (l**3 * l0p)) * xi12 - _col(cos0 / (l * l0)) * xi12) / _col(sin0)
    db3 = xi12 / _col(l * l0p * sin0)                                  # S46
    db = jnp.stack([db1, db2, db3], axis=1)

    k_cross = 1.0 / _col(2.0 * area * l * l0p * sin0)
    k_len = _col(2.0 * area / (l**3 * l0p * sin0))
    dc1 = k_cross * jnp.cross(normal, xi23) + k_len * xi12             # S47
    dc2 = -k_cross * jnp.cross(normal, xi13) - k_len * xi12            # S48 (corrected)
    dc3 = k_cross * jnp.cross(normal, xi12)                            # S49
    dc = jnp.stack([dc1, dc2, dc3], axis=1)
    return a, b, c, da, db, dc


def _area_gradient(xi12, xi13, normal):
    """dA/dx of every triangle vertex, ``[t, 3, 3]`` (S40 and its x2, x3 analogues)."""
    inv = 1.0 / _col(2.0 * jnp.linalg.norm(normal, axis=-1))          # 1/(4A)
    d2 = -inv * jnp.cross(normal, xi13)
    d3 = inv * jnp.cross(normal, xi12)
    d1 = inv * jnp.cross(normal, xi13 - xi12)                          # S40: -n* x xi_32/(4A)
    return jnp.stack([d1, d2, d3], axis=1)


# ------------------------------------------------------------------ S9 and S39-S54
def _lim_partials(a, b, c, ref: Reference, params: MembraneParams):
    """dU_t/da, dU_t/db, dU_t/dc of S9 per triangle."""
    alpha = a * c - 1.0
    trace = a * a + b * b + c * c
    beta = trace / (2.0 * a * c) - 1.0
    du_dalpha = ref.area * (0.5 * params.area_modulus * (
        2.0 * alpha + 3.0 * params.a3 * alpha**2 + 4.0 * params.a4 * alpha**3)
        + params.shear_modulus * params.b1 * beta)
    du_dbeta = ref.area * params.shear_modulus * (
        1.0 + params.b1 * alpha + 2.0 * params.b2 * beta)
    # alpha = a c - 1; beta = (a^2 + b^2 + c^2)/(2 a c) - 1
    dbeta_da = (a * a - b * b - c * c) / (2.0 * a * a * c)
    dbeta_db = b / (a * c)
    dbeta_dc = (c * c - a * a - b * b) / (2.0 * a * c * c)
    return (du_dalpha * c + du_dbeta * dbeta_da,
            du_dbeta * dbeta_db,
            du_dalpha * a + du_dbeta * dbeta_dc)


def held_axis_components(positions, ref: Reference):
    """``(m_x, m_y)`` of S55-S59 per triangle, ``[t]`` each (values only: held fixed).

    Written out again here rather than imported, so that the check is independent of
    :func:`dpdjax.membrane.axis.axis_components` (which also floors |m_par|; the
    difference is ~1e-24 relative).
    """
    if ref.axis_vertices is None:
        m_star = ref.constant_axis
    else:
        bottom, top = ref.axis_vertices
        m_star = positions[top] - positions[bottom]                    # S55
    xi12, xi13, normal = _triangle_vectors(positions, ref.triangles)
    n = normal / _col(jnp.linalg.norm(normal, axis=-1))                 # S57
    m_par = m_star - n * _col(_dot(n, m_star))                          # S56
    m_norm = jnp.linalg.norm(m_par, axis=-1)
    n_cross = jnp.cross(n, xi12)
    m_x = _dot(m_par, xi12) / (m_norm * jnp.linalg.norm(xi12, axis=-1))           # S58
    m_y = _dot(m_par, n_cross) / (m_norm * jnp.linalg.norm(n_cross, axis=-1))     # S59
    return m_x, m_y


def _anisotropic_partials(a, b, c, m_x, m_y, ref: Reference, params: MembraneParams):
    """dU_t/da, db, dc of the S14 addition with (m_x, m_y) fixed, via S50-S54.

    U_t = A0 [2 (mu_L - mu) I3 + c I4^2 / 2] with I4 = (I4^C - |m|^2)/2 and
    I3 = (I3^C - 2 I4^C + |m|^2)/4 (S50-S51), so
    dU_t/dI3^C = A0 (mu_L - mu)/2 and dU_t/dI4^C = A0 (c I4 / 2 - (mu_L - mu)).
    """
    mxx, mxy, myy = m_x * m_x, m_x * m_y, m_y * m_y
    b2c2 = b * b + c * c
    # S53 with d/dx -> d/da, d/db, d/dc
    di3_da = mxx * (4.0 * a**3 + 2.0 * a * b * b) \
        + 2.0 * mxy * (3.0 * a * a * b + b**3 + b * c * c) + 2.0 * myy * a * b * b
    di3_db = mxx * 2.0 * a * a * b + 2.0 * mxy * (a**3 + 3.0 * a * b * b + a * c * c) \
        + myy * (2.0 * a * a * b + 4.0 * b2c2 * b)
    di3_dc = 4.0 * mxy * a * b * c + 4.0 * myy * b2c2 * c
    # S54
    di4_da = 2.0 * mxx * a + 2.0 * mxy * b
    di4_db = 2.0 * mxy * a + 2.0 * myy * b
    di4_dc = 2.0 * myy * c
    i4c = mxx * a * a + 2.0 * mxy * a * b + myy * b2c2                  # S51
    i4 = 0.5 * (i4c - (mxx + myy))
    excess = params.longitudinal_shear - params.shear_modulus
    du_di3c = ref.area * 0.5 * excess
    du_di4c = ref.area * (0.5 * params.anisotropic_stiffness * i4 - excess)
    return (du_di3c * di3_da + du_di4c * di4_da,
            du_di3c * di3_db + du_di4c * di4_db,
            du_di3c * di3_dc + du_di4c * di4_dc)


def elastic_forces(positions, ref: Reference, params: MembraneParams, *,
                   isotropic: bool = True, anisotropic: bool = False):
    """In-plane forces (S39): the chosen parts of S14 through one chain rule.

    Both parts share a, b, c and their gradients, so they are computed once and the
    per-triangle ``dU/da, dU/db, dU/dc`` summed before the single scatter.

    Args:
      positions: ``[n, 3]``.
      ref, params: reference and parameters.
      isotropic: include S9.
      anisotropic: include the S14 addition with the axis held fixed (S39).

    Returns:
      ``[n, 3]`` forces.
    """
    a, b, c, da, db, dc = deformation_gradient_derivatives(positions, ref)
    ua = ub = uc = jnp.zeros_like(a)
    if isotropic:
        pa, pb, pc = _lim_partials(a, b, c, ref, params)
        ua, ub, uc = ua + pa, ub + pb, uc + pc
    if anisotropic:
        m_x, m_y = held_axis_components(positions, ref)
        pa, pb, pc = _anisotropic_partials(a, b, c, m_x, m_y, ref, params)
        ua, ub, uc = ua + pa, ub + pb, uc + pc
    per_vertex = -(ua[:, None, None] * da + ub[:, None, None] * db + uc[:, None, None] * dc)
    return _scatter(positions.shape[0], ref.triangles, per_vertex)


def lim_forces(positions, ref: Reference, params: MembraneParams):
    """Isotropic S9 forces, ``[n, 3]``."""
    return elastic_forces(positions, ref, params, isotropic=True, anisotropic=False)


def anisotropic_forces(positions, ref: Reference, params: MembraneParams):
    """Forces of the orthotropic addition of S14 with the axis held fixed (S39), ``[n, 3]``."""
    return elastic_forces(positions, ref, params, isotropic=False, anisotropic=True)


# ----------------------------------------------------------------------- S60-S63
def kantor_forces(positions, ref: Reference, params: MembraneParams):
    """Kantor bending forces S60-S63 (corrected, see module docstring), ``[n, 3]``.

    Pair ``(x1, x2, x3, x4)`` of Fig. S2: ``xi = xi_12 x xi_13``, ``zeta = xi_41 x xi_43``,
    ``cos theta = xi.zeta/(|xi||zeta|)``, ``sin theta`` positive iff
    ``(xi - zeta) . xi_24 > 0``.
    """
    dih = ref.dihedrals
    x1, x2, x3, x4 = (positions[dih[:, k]] for k in range(4))
    xi = jnp.cross(x2 - x1, x3 - x1)
    zeta = jnp.cross(x1 - x4, x3 - x4)
    norm_xi = jnp.linalg.norm(xi, axis=-1)
    norm_zeta = jnp.linalg.norm(zeta, axis=-1)
    cos_t = _dot(xi, zeta) / (norm_xi * norm_zeta)
    sign = jnp.where(_dot(xi - zeta, x4 - x2) > 0, 1.0, -1.0)
    sin_t = sign * jnp.linalg.norm(jnp.cross(xi, zeta), axis=-1) / (norm_xi * norm_zeta)
    sin0, cos0 = ref.sin_spontaneous, ref.cos_spontaneous
    # beta_b = -kappa sin(theta - theta0)/sin(theta); the sin0/sin term is dropped for
    # flat references (sin0 == 0) where it is exactly zero (and could be 0/0).
    ratio = jnp.where(sin0 == 0.0, 0.0, sin0 / jnp.where(sin0 == 0.0, 1.0, sin_t))
    beta = params.bending * (cos_t * ratio - cos0)
    b11 = _col(-beta * cos_t / norm_xi**2)
    b12 = _col(beta / (norm_xi * norm_zeta))
    b22 = _col(-beta * cos_t / norm_zeta**2)
    xi13, xi21, xi31, xi32 = x3 - x1, x1 - x2, x1 - x3, x2 - x3
    xi14, xi43 = x4 - x1, x3 - x4
    cross = jnp.cross
    f1 = b11 * cross(xi, xi32) + b12 * (cross(xi, xi43) + cross(zeta, xi32)) \
        + b22 * cross(zeta, xi43)                                                   # S60
    f2 = b11 * cross(xi, xi13) + b12 * cross(zeta, xi13)                           # S61
    f3 = b11 * cross(xi, xi21) + b12 * (cross(xi, xi14) + cross(zeta, xi21)) \
        + b22 * cross(zeta, xi14)                                                   # S62
    f4 = b12 * cross(xi, xi31) + b22 * cross(zeta, xi31)                           # S63 (corrected)
    return _scatter(positions.shape[0], dih, jnp.stack([f1, f2, f3, f4], axis=1))


# --------------------------------------------------------------------- penalties
def area_penalty_forces(positions, ref: Reference, params: MembraneParams):
    """Forces of k_A (A - A0)^2/(2 A0): -k_A (A - A0)/A0 dA/dx, ``[n, 3]``."""
    xi12, xi13, normal = _triangle_vectors(positions, ref.triangles)
    total = 0.5 * jnp.sum(jnp.linalg.norm(normal, axis=-1))
    scale = -params.area_penalty * (total - ref.total_area) / ref.total_area
    return _scatter(positions.shape[0], ref.triangles,
                    scale * _area_gradient(xi12, xi13, normal))


def volume_penalty_forces(positions, ref: Reference, params: MembraneParams):
    """Forces of k_V (V - V0)^2/(2 V0), V = -(1/6) sum x1.(x2 x x3), ``[n, 3]``."""
    x1, x2, x3 = (positions[ref.triangles[:, k]] for k in range(3))
    volume = -jnp.sum(x1 * jnp.cross(x2, x3)) / 6.0
    scale = -params.volume_penalty * (volume - ref.total_volume) / ref.total_volume
    dv = -jnp.stack([jnp.cross(x2, x3), jnp.cross(x3, x1), jnp.cross(x1, x2)], axis=1) / 6.0
    return _scatter(positions.shape[0], ref.triangles, scale * dv)


# ------------------------------------------------------------------------- total
@functools.partial(jax.jit, static_argnames="model")
def closed_form_forces(positions, ref: Reference, params: MembraneParams,
                       model: MembraneModel = MembraneModel()):
    """Total closed-form membrane force, ``[n, 3]``, jit-compiled.

    Honours the flags of ``model`` except ``hold_axis``: the orthotropic part is always
    the held-axis force of S39 (compare with ``hold_axis=True``).
    """
    forces = jnp.zeros_like(positions)
    if model.elasticity != "none":
        forces = forces + elastic_forces(positions, ref, params, isotropic=True,
                                         anisotropic=model.elasticity == "orthotropic")
    if model.bending:
        forces = forces + kantor_forces(positions, ref, params)
    if model.area_penalty:
        forces = forces + area_penalty_forces(positions, ref, params)
    if model.volume_penalty:
        forces = forces + volume_penalty_forces(positions, ref, params)
    return forces
