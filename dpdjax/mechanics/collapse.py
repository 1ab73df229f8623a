"""Collapse pressure of gas vesicles, and its derivative (issue 19).

The critical pressure dp_c of a closed shell under a uniform pressure difference is
where the lowest eigenvalue lambda of the Hessian of ``Pi = U + dp V`` (free DOFs,
rigid modes pinned) on the equilibrium path crosses zero
(:mod:`~dpdjax.mechanics.continuation`). Here it is located to round-off, not to a
bisection bracket: :func:`critical_pressure` brackets the crossing by continuation and
then solves ``lambda(dp) = 0`` by Newton's method with the exact d lambda / d dp of
:func:`critical_sensitivities`.

Implicit differentiation (:func:`critical_sensitivities`). On the path ``g(x; q) =
dPi/dx = 0`` (q: the pressure or any parameter), the lowest eigenpair (lambda, v), |v| =
1, has ``d lambda / dq = d_q f - w . d_q g`` with ``f(x; q) = v . H(x; q) v`` and ``w``
the solution of ``H w = d_x f`` (Hellmann-Feynman plus the path's response dx/dq =
-H^-1 d_q g, folded into one adjoint solve). At the critical point H is singular along
v; the adjoint is solved in the complement of v by the bordered system ``[[H, v], [v^T,
0]]``, which is exact when ``v . d_x f = D^3 Pi[v, v, v] = 0``: a symmetric bifurcation,
as for the GV's n >= 2 lobes (v and -v are the same mode turned by pi / n) and
whatever the mesh's small asymmetries leave of it (reported as ``cubic``). Then
``d dp_c / d theta = -(d lambda / d theta) / (d lambda / d dp)`` for every field theta of
:class:`~dpdjax.membrane.MembraneParams`.

GV walls of other diameters (:func:`gv_wall`): Table S3's wall (E_t, E_l, nu_lt, h,
f_scale, so K_a, mu, mu_L, c, kappa_b are the same in N/m and J) on a cylinder of the
given diameter, height and cone height, in the GV unit set (r_c = 35 nm). A model
pressure converts to MPa as ``dp_model (k_BT0 / r_c^3) / f_scale`` (:func:`to_mpa`):
every elastic coefficient was multiplied by f_scale, so the pressures they resist
were too.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from .. import units
from ..membrane import MembraneParams
from .continuation import continuation
from .loads import make_load
from .problem import Problem
from .shells import gv_geometry, gv_params
from .solve import Equilibrium, NotConvergedError, solve

__all__ = ["BRIGHT_WALSBY", "bright_walsby", "gv_wall", "to_mpa", "CriticalPoint",
           "critical_pressure", "critical_sensitivities", "radial_mode", "mode_numbers"]

BRIGHT_WALSBY = (461.0, -1.53)
"""Bright & Walsby, Microbiology 145, 2769 (1999): p_c = 461 d^-1.53 MPa, d in nm."""

NEWTON_RTOL = 1e-8
"""Relative change of dp at which the Newton iteration on lambda(dp) = 0 stops."""
NEWTON_STEPS = 30
LAMBDA_FLOOR = 1e-4
"""The approach also stops when lambda has fallen below this fraction of its value at
the bracket: with lambda ~ sqrt(dp_c - dp), dp is then within 1e-8 of the bracket's
distance from dp_c, and closer still the soft mode's share of each equilibrium is set
by the solver's tolerance (lambda stalls)."""
STALL = 0.9
"""A full step (95 % of the way to the predicted root) that lowers lambda by less than
10 % has stalled (see LAMBDA_FLOOR): with lambda ~ sqrt(dp_c - dp) it should fall ~4x."""
SHORT_OF_ROOT = 0.05
"""Each step aims this fraction short of the predicted root, so that the path stays
stable (past dp_c the descent solver leaves it for a buckled state)."""
SOLVE_RTOL = 1e-12
"""Force tolerance of the equilibria on the way (relative to the load): lambda, and its
derivative, need the path to round-off."""
SOLVE_ATOL = 1e-14
"""The absolute floor of that tolerance, in the membrane's force unit
(:meth:`~dpdjax.mechanics.problem.Problem.force_unit`), below the solver's default
(``ROUNDOFF_FORCE`` = 1e-11). Near the limit point a residual r leaves the soft mode's
amplitude uncertain by r / lambda, and lambda^2 by ~2 r D^3Pi[v,v,v], whatever lambda is:
at the default floor dp_c of the coarse GV scattered by 5e-10 relative between runs
(lambda differing by 5e-5 relative at the same dp); the forces' round-off is ~1e-16 of
the moduli x edge, so the floor can be 1e-14 of it."""


def bright_walsby(diameter_nm):
    """The measured critical collapse pressure (MPa) of GVs of diameter ``d`` (nm)."""
    a, b = BRIGHT_WALSBY
    return a * np.asarray(diameter_nm, dtype=float)**b


def gv_wall(diameter_nm: float, height_nm: float = 500.0, cone_height_nm: float = 75.0,
            bending_anisotropy: float = 0.0) -> tuple[dict, MembraneParams]:
    """Table S3's GV wall on a vesicle of the given size (module docstring).

    Returns:
      ``(geometry, params)``: ``{"diameter", "height", "cone_height", "radius",
      "cylinder_height"}`` in r_c, and the :class:`MembraneParams` (GV unit set) with
      ``bending_anisotropy`` (Delta kappa_b, k_BT0) added.
    """
    for name, value in (("diameter_nm", diameter_nm), ("height_nm", height_nm),
                        ("cone_height_nm", cone_height_nm)):
        if not value > 0:
            raise ValueError(f"gv_wall: {name} = {value}; allowed: > 0")
    if not height_nm > 2 * cone_height_nm:
        raise ValueError(f"gv_wall: height_nm = {height_nm}; allowed: > 2 x cone_height_nm "
                         f"= {2 * cone_height_nm}")
    inputs = units.GVInputs(diameter=diameter_nm * 1e-9, height=height_nm * 1e-9,
                            cone_height=cone_height_nm * 1e-9)
    params = gv_params(inputs)._replace(bending_anisotropy=float(bending_anisotropy))
    return gv_geometry(inputs), params


def to_mpa(pressure_model: float, unit_set: units.UnitSet = units.GV_UNITS) -> float:
    """A model pressure of the f_scale-d shell in MPa (module docstring)."""
    return unit_set.to_si(float(pressure_model), "Pa") / unit_set.f_scale / 1e6


@dataclasses.dataclass
class CriticalPoint:
    """Result of :func:`critical_pressure`.

    Attributes:
      pressure: dp_c (model units).
      state: the last stable equilibrium on the path, within ``NEWTON_RTOL`` of dp_c.
      eigenvalue: the lowest Hessian eigenvalue there (> 0, ~0).
      mode: ``[m]`` its unit eigenvector on the free DOFs (the buckling mode).
      second: the next eigenvalue (the lobe's partner, split by the mesh).
      d_eigenvalue_d_pressure: d lambda / d dp at ``state`` (negative).
      newton: ``[(dp, lambda)]`` of the stable points of the approach.
    """

    pressure: float
    state: Equilibrium
    eigenvalue: float
    mode: np.ndarray
    second: float
    d_eigenvalue_d_pressure: float
    newton: list


def _tolerance(problem, params) -> dict:
    return {"rtol": SOLVE_RTOL, "atol": SOLVE_ATOL * problem.force_unit(params)}


def _eigenpairs(problem, params, load, free):
    values, vectors = problem.lowest_eigenpairs(free, params, load, k=2)
    return values, vectors / np.linalg.norm(vectors, axis=0)


def critical_pressure(problem: Problem, params: MembraneParams, guess: float, *,
                      start: float = 0.6, stop: float = 3.0, steps: int = 30,
                      log=None) -> CriticalPoint:
    """dp_c located to ``NEWTON_RTOL``, or as closely as lambda resolves it (module
    docstring; ``LAMBDA_FLOOR``, ``STALL``).

    Args:
      problem: a closed shell (``make_problem``), float64.
      params: its parameters.
      guess: an estimate of dp_c (e.g. Donnell's,
        :func:`~dpdjax.mechanics.shells.donnell_buckling_pressure`).
      start, stop, steps: the bracketing continuation runs over ``steps`` pressures
        from ``start`` to ``stop`` x ``guess``. Short steps follow the path more
        faithfully, and the answer can depend on them where the path has several stable
        branches: on the coarse 250 nm GV (edge 0.8, 176 vertices, Delta kappa_b = 324)
        steps of 0.27 x the guess found dp_c = 82.4 (n = 3), steps of 0.083 x (the
        default) 69.1 (n = 2); check dp_c at a finer step where it matters.
      log: optional ``str -> None`` per step.

    Raises:
      RuntimeError: no instability up to ``stop x guess``, or Newton did not converge.
      NotConvergedError: unstable already at ``start x guess / 64`` (each time the first
        load is unstable or not solved from the reference shape, the bracket starts 4x
        lower, with 4 more steps).
    """
    progress = None if log is None else (
        lambda v, s, lam: log(f"    dp = {v:10.4f}  lowest eigenvalue {lam:11.4e}"))
    for attempt in range(4):          # a guess far above dp_c: start lower
        values = np.linspace(start, stop, steps) * guess
        try:
            path = continuation(problem, params, lambda p: make_load(problem, pressure=p),
                                values, bisections=3, post_buckling=False,
                                solve_kwargs=_tolerance(problem, params), progress=progress)
            break
        except NotConvergedError:          # unstable, or unsolved from the reference
            if attempt == 3:
                raise
            start, steps = start / 4, steps + 4
    if path.critical is None:
        raise RuntimeError(f"critical_pressure: stable up to dp = {values[-1]:g} "
                           f"({stop} x the guess {guess:g}); raise stop")
    lo, hi = path.critical_bracket
    p = lo
    # from the bisection's own stable state at lo: from an earlier step's state, Newton
    # can land on another branch (measured: an unstable one, lambda = -357, on the 250 nm
    # GV at Delta kappa_b = 336.4, which then reported a dp_c 14 % low)
    state = solve(problem, params, make_load(problem, pressure=p), path.critical_free,
                  **_tolerance(problem, params))
    point = _stable_point(problem, params, p, state, slope=True)
    if not point.eigenvalue > 0.0:
        raise RuntimeError(f"critical_pressure: the stable state at dp = {p:g} re-solved "
                           f"to lambda = {point.eigenvalue:.3e}; no stable start for the "
                           f"approach")
    history, previous = [(p, point.eigenvalue)], None
    for _ in range(NEWTON_STEPS):
        step = _root_step(point, previous)
        if log is not None:
            log(f"    dp = {p:.12g}  lambda = {point.eigenvalue:.3e} (next "
                f"{point.second:.3e})  predicted dp_c = {p + step:.12g}")
        if abs(step) <= NEWTON_RTOL * abs(p) or point.eigenvalue < LAMBDA_FLOOR * history[0][1]:
            return _answer(problem, params, point, p + step, history)
        predicted, halved = p + step, False
        for _ in range(NEWTON_STEPS):          # aim a hair short of the predicted root
            trial_p = p + (1.0 - SHORT_OF_ROOT) * step
            trial = solve(problem, params, make_load(problem, pressure=trial_p), state.free,
                          max_iter=25, on_failure="return", **_tolerance(problem, params))
            if trial.converged:
                candidate = _stable_point(problem, params, trial_p, trial)
                if 0.0 < candidate.eigenvalue < point.eigenvalue:
                    break
            step, halved = 0.5 * step, True    # overshot, or left the path: shorter
        else:
            break
        if not halved and candidate.eigenvalue > STALL * point.eigenvalue:
            # lambda stalls: the soft mode's share of the state is round-off now; the
            # last prediction made from states that still resolved it is the answer
            return _answer(problem, params, point, predicted, history)
        previous = (p, point.eigenvalue)
        p, state, point = trial_p, trial, candidate
        history.append((p, point.eigenvalue))
    raise RuntimeError(f"critical_pressure: the root of lambda(dp) not reached to "
                       f"{NEWTON_RTOL:g} in {NEWTON_STEPS} steps: {history}")


def _stable_point(problem, params, pressure, state, slope: bool = False) -> CriticalPoint:
    """The eigenpairs at a stable equilibrium on the path, and with ``slope`` d lambda /
    d dp (an adjoint solve: only the first step and the answer need it)."""
    values, vectors = _eigenpairs(problem, params, make_load(problem, pressure=pressure),
                                  state.free)
    point = CriticalPoint(pressure, state, float(values[0]), vectors[:, 0],
                          float(values[1]), np.nan, [])
    if slope:
        point.d_eigenvalue_d_pressure = critical_sensitivities(
            problem, params, point)["d_eigenvalue_d_pressure"]
    return point


def _answer(problem, params, point: CriticalPoint, pressure, history) -> CriticalPoint:
    """``point`` (the last stable state) reporting ``pressure`` as dp_c, with its slope
    (at the state's dp; already there when the approach's first point is the answer)."""
    if np.isnan(point.d_eigenvalue_d_pressure):
        point.d_eigenvalue_d_pressure = critical_sensitivities(
            problem, params, point)["d_eigenvalue_d_pressure"]
    point.pressure, point.newton = pressure, history
    return point


def _root_step(point: CriticalPoint, previous) -> float:
    """The step in dp to the root of F = lambda^2: Newton's from (F, F') at the first
    point, then the secant through the last two. F, not lambda: the mesh's imperfection
    turns the bifurcation into a limit point, where lambda ~ sqrt(dp_c - dp) and F is
    linear. The secant uses only measured eigenvalues: close to dp_c the soft mode's
    share of the equilibrium is set by the solver's tolerance, and the exact slope of
    one state is a poorer guide than two states."""
    f = point.eigenvalue**2
    if previous is None:
        return -f / (2.0 * point.eigenvalue * point.d_eigenvalue_d_pressure)
    f_previous = previous[1]**2
    return -f * (point.pressure - previous[0]) / (f - f_previous)


def critical_sensitivities(problem: Problem, params: MembraneParams,
                           point: CriticalPoint) -> dict:
    """d lambda / d dp, d lambda / d theta and d dp_c / d theta at ``point`` (module
    docstring), for every field theta of :class:`MembraneParams`.

    Returns:
      ``{"d_eigenvalue_d_pressure", "d_eigenvalue_d_params" (MembraneParams),
      "d_pressure_d_params" (MembraneParams), "cubic"}``; ``cubic`` is
      |D^3 Pi[v, v, v]| / |d_x f|, the asymmetry the bordered adjoint neglects.
    """
    params = jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), params)
    load = make_load(problem, pressure=point.pressure)
    free = jnp.asarray(point.state.free)
    v = jnp.asarray(point.mode)

    # f = v . H v, the Rayleigh quotient of the unit mode, and its gradients (jit)
    df_dx, df_dth, df_dload = problem.curvature_gradients(free, params, load, v)
    hess = problem.hessian(np.asarray(free), params, load)
    vn = np.asarray(v)
    rhs = np.asarray(df_dx)
    w = scipy.sparse.linalg.spsolve(hess.tocsc(), rhs)

    dg_dth, dg_dload = problem.adjoint_gradients(free, params, load, jnp.asarray(w))
    dlam_dp = float(df_dload.pressure - dg_dload.pressure)
    dlam_dth = jax.tree.map(lambda a, b: float(a - b), df_dth, dg_dth)
    dp_dth = jax.tree.map(lambda d: -d / dlam_dp, dlam_dth)
    return {"d_eigenvalue_d_pressure": dlam_dp, "d_eigenvalue_d_params": dlam_dth,
            "d_pressure_d_params": dp_dth,
            "cubic": float(abs(vn @ rhs) / max(np.linalg.norm(rhs), 1e-300))}


def radial_mode(mesh, problem: Problem, mode) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(phi, z, radial)`` of every vertex: the radial part of a mode on the free DOFs
    (the fixed DOFs carry none), about the z axis."""
    disp = np.zeros(problem.n_vertices * 3)
    disp[problem.free_index] = np.asarray(mode)
    disp = disp.reshape(-1, 3)
    x = mesh.vertices
    phi = np.arctan2(x[:, 1], x[:, 0])
    return phi, x[:, 2], disp[:, 0] * np.cos(phi) + disp[:, 1] * np.sin(phi)


def mode_numbers(mesh, problem: Problem, mode) -> dict:
    """The circumferential wave number n and the axial half-wave count m of a GV mode.

    The radial part of the mode (:func:`radial_mode`) at each cylinder vertex, its
    angular Fourier power by n over the whole cylinder (n from the largest), and m the
    number of sign changes + 1 along z of that harmonic's amplitude per ring (rings by
    rounding z to the ring spacing).
    """
    phi, z, radial = radial_mode(mesh, problem, mode)
    r = np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1])
    radius = np.median(r)
    cyl = np.abs(r - radius) < 1e-6 * radius
    phi, z, radial = phi[cyl], z[cyl], radial[cyl]
    power = [abs(np.sum(radial * np.exp(-1j * n * phi)))**2 for n in range(0, 13)]
    n_best = int(np.argmax(power))
    spacing = np.min(np.diff(np.unique(np.round(z, 9))))
    rings = np.round((z - z.min()) / spacing).astype(int)
    coeff = np.array([np.sum(radial[rings == k] * np.exp(-1j * n_best * phi[rings == k]))
                      for k in np.unique(rings)])
    # each ring's coefficient projected on the phase of the largest ring's
    ref = coeff[np.argmax(np.abs(coeff))]
    amp = np.real(coeff * np.conj(ref)) / abs(ref)
    signs = np.sign(amp[np.abs(amp) > 0.05 * abs(ref)])
    half_waves = 1 + int(np.sum(signs[1:] != signs[:-1]))
    return {"n": n_best, "m": half_waves,
            "power_fraction": float(power[n_best] / max(sum(power), 1e-300))}
