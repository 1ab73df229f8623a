"""Simulated experiments whose outcome is differentiable in the membrane parameters.

Each case turns named parameters (MembraneParams field names, e.g. ``area_modulus``)
into a loss and its gradient (:meth:`value_and_grad`), ready for
:func:`dpdjax.fit.minimize`:

* :class:`SheetCase` (S3.1): stretch a flat sheet (m = e_x) along x and y by consistent
  edge tractions and shear it by an affine boundary displacement; measure E_l, nu_lt,
  E_t and G as the SI does (strains from the side positions, shear stress from the
  reaction on the top side). Gradient: adjoint of each equilibrium.
* :class:`NonlinearSheetCase`: an equibiaxial large-strain stress-strain curve of an
  isotropic S9 sheet, to fit the nonlinear a3, a4 (equibiaxial strain has beta = 0, so
  the curve probes K_a, a3, a4 only).
* :class:`GasVesicleCase` (S3.3): stretch a GV along its axis (S74) and twist its ends
  by +-theta/2 (Fig. S7), measuring E_l and G as ``experiments/gv_mechanics.py`` does.
* :class:`DynamicShellCase`: a membrane-only microbubble integrated with the modified
  velocity-Verlet (S81-S84) plus a viscous drag for >= 1,000 steps from an inflated
  start; the loss compares the volume history with a target history. Gradient: reverse
  mode through the integrator, checkpointed (:func:`dpdjax.fit.checkpointed_rollout`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse.linalg

from . import elastic, integrate, quasistatic as qs
from .fit import make_equilibrium_gradient
from .membrane import (MembraneModel, MembraneParams, enclosed_volume, membrane_forces,
                       reference_geometry)
from .mesh import gas_vesicle, icosphere, sheet

__all__ = ["SheetCase", "NonlinearSheetCase", "GasVesicleCase", "DynamicShellCase",
           "params_with", "sheet_moduli_for"]


def params_with(base: MembraneParams, values: Mapping) -> MembraneParams:
    """``base`` with the named fields replaced (values may be traced)."""
    unknown = set(values) - set(MembraneParams._fields)
    if unknown:
        raise ValueError(f"unknown parameter(s) {sorted(unknown)}; allowed: "
                         f"{list(MembraneParams._fields)}")
    return base._replace(**{k: jnp.asarray(v, jnp.float64) for k, v in values.items()})


def sheet_moduli_for(targets: Mapping) -> dict:
    """Continuum moduli (S24-S27) of engineering-constant targets (E_t, E_l, nu_lt, G)."""
    ka, mu, mul, c = (float(v) for v in elastic.orthotropic_moduli(
        targets["E_t"], targets["E_l"], targets["nu_lt"], targets["G"]))
    return {"area_modulus": ka, "shear_modulus": mu, "longitudinal_shear": mul,
            "anisotropic_stiffness": c}


def _lu_solver(problem: qs.Problem, params, load, free):
    lu = scipy.sparse.linalg.splu(problem.hessian(free, params, load).tocsc())
    return lu.solve


@dataclasses.dataclass
class _Experiment:
    problem: qs.Problem
    load: qs.Load
    measure: callable          # (free, params) -> dict of measured constants (jnp)
    initial: np.ndarray | None = None


class _EquilibriumCase:
    """Shared machinery: a list of equilibrium experiments and a relative-error loss."""

    experiments: list
    base: MembraneParams
    targets: dict
    solve_rtol: float = 1e-9
    """Equilibrium tolerance relative to the load; the absolute round-off floor of
    :mod:`dpdjax.quasistatic` (sized by the moduli) is turned off because the loads of a
    small-strain measurement are small against it. Measured: the force round-off of
    the S3.1 sheet is ~4e-13, 1e-9 of its shear load at strain 1e-3 is ~3e-12."""

    def _solve(self, experiment, params):
        eq = qs.solve(experiment.problem, params, experiment.load,
                      initial=experiment.initial, rtol=self.solve_rtol, atol=0.0)
        experiment.initial = eq.free      # warm start for the next evaluation
        return eq

    def measure(self, values: Mapping) -> dict:
        """Measured quantities at the named parameter values (one solve each)."""
        params = params_with(self.base, values)
        out = {}
        for experiment in self.experiments:
            eq = self._solve(experiment, params)
            out.update({k: float(v) for k, v in
                        experiment.measure(jnp.asarray(eq.free), params).items()})
        return out

    def _gradient_fn(self, experiment, names):
        """The compiled adjoint of one experiment (built once per set of names)."""
        # the targets enter the compiled loss as constants: part of the key, so changing
        # them after a first evaluation compiles a new loss instead of reusing the old one
        key = (id(experiment), tuple(sorted(names)), tuple(sorted(self.targets.items())))
        cache = self.__dict__.setdefault("_gradient_cache", {})
        if key not in cache:
            probe = experiment.measure(
                jnp.asarray(experiment.problem.free_values(
                    experiment.problem.reference_positions)), self.base)
            keys = [k for k in probe if k in self.targets]

            def loss(free, th):
                measured = experiment.measure(free, params_with(self.base, th))
                return sum((measured[k] / self.targets[k] - 1.0) ** 2 for k in keys)

            def energy(free, th):
                return experiment.problem.potential(free, params_with(self.base, th),
                                                    experiment.load)

            cache[key] = make_equilibrium_gradient(energy, loss)
        return cache[key]

    def value_and_grad(self, values: Mapping):
        """``(loss, {name: dloss/dname})``; loss = sum over targets of (meas/target - 1)^2."""
        theta = {k: jnp.asarray(v, jnp.float64) for k, v in values.items()}
        params = params_with(self.base, theta)
        total, grad = 0.0, {k: 0.0 for k in theta}
        for experiment in self.experiments:
            eq = self._solve(experiment, params)
            free = jnp.asarray(eq.free)
            value, g = self._gradient_fn(experiment, theta)(
                free, theta, hessian_solve=_lu_solver(experiment.problem, params,
                                                      experiment.load, free))
            total += float(value)
            for k in theta:
                grad[k] += float(g[k])
        return total, grad


class SheetCase(_EquilibriumCase):
    """Measure (E_l, nu_lt, E_t, G) of the discrete S3.1 sheet (see module docstring).

    Args:
      targets: ``{"E_t", "E_l", "nu_lt", "G"}`` to fit (those present enter the loss).
      base: parameters not being fitted (bending is off: a flat sheet).
      size: sheet sides in r_c; ``edge_length``: mesh resolution.
      strain: the strain each experiment aims at (loads sized from the targets). The
        constants of S22 are small-strain limits; at 1e-3 the geometric nonlinearity
        of S9/S14 shifts the measured ones by O(1e-3) relative, well inside the 0.5%
        recovery asked for, while the loads stay ~1e6 x above the force round-off.
    """

    def __init__(self, targets: Mapping, base: MembraneParams = MembraneParams(), *,
                 size=(8.0, 4.0), edge_length=0.5, strain=1e-3):
        self.targets = dict(targets)
        self.base = base
        mesh = sheet(size[0], size[1], edge_length)
        self.mesh = mesh
        model = MembraneModel(elasticity="orthotropic", bending=False)
        axis = (1.0, 0.0, 0.0)
        X = mesh.vertices
        g = mesh.groups
        lx, ly = size
        # Stretching: dead tractions on opposite sides; z fixed (in-plane problem);
        # translations pinned (tensile dead loads stiffen rotations, qs.make_problem).
        stretch = qs.make_problem(mesh, base, model=model, axis=axis, fixed={"all": "z"},
                                  pin_rigid="translations")

        def spans(free, load, problem):
            x = problem.positions(free, load)
            ex = (x[g["right"], 0].mean() - x[g["left"], 0].mean()) / (
                X[g["right"], 0].mean() - X[g["left"], 0].mean()) - 1.0
            ey = (x[g["top"], 1].mean() - x[g["bottom"], 1].mean()) / (
                X[g["top"], 1].mean() - X[g["bottom"], 1].mean()) - 1.0
            return ex, ey

        def traction_load(sides, component, sigma):
            t = np.zeros(3)
            t[component] = sigma
            forces = (qs.edge_traction_forces(mesh, sides[1], t)
                      + qs.edge_traction_forces(mesh, sides[0], -t))
            return qs.make_load(stretch, forces=forces)

        sigma_x = self.targets.get("E_l", 1.0) * strain
        sigma_y = self.targets.get("E_t", 1.0) * strain
        load_x = traction_load(("left", "right"), 0, sigma_x)
        load_y = traction_load(("bottom", "top"), 1, sigma_y)

        def measure_x(free, params):
            ex, ey = spans(free, load_x, stretch)
            return {"E_l": sigma_x / ex, "nu_lt": -ey / ex}

        def measure_y(free, params):
            ex, ey = spans(free, load_y, stretch)
            return {"E_t": sigma_y / ey, "nu_tl": -ex / ey}

        # Shear: every boundary vertex displaced affinely, u_x = gamma (y - ly/2); the
        # interior relaxes (uniform for the CST sheet). sigma_xy = top reaction / lx.
        boundary = np.zeros(mesh.n_vertices, dtype=bool)
        boundary[mesh.boundary_vertices] = True
        clamp = qs.dof_mask(mesh, {"all": "z"})
        clamp[boundary, :2] = True
        shear = qs.make_problem(mesh, base, model=model, axis=axis, fixed=clamp)
        disp = np.zeros_like(X)
        disp[:, 0] = strain * (X[:, 1] - 0.5 * ly)
        load_s = qs.make_load(shear, displacements=disp)
        top = jnp.asarray(g["top"])

        def measure_shear(free, params):
            x = shear.positions(free, load_s)
            reaction = jax.grad(shear.full_potential)(x, params, load_s)
            return {"G": jnp.sum(reaction[top, 0]) / lx / strain}

        self.experiments = [_Experiment(stretch, load_x, measure_x),
                            _Experiment(stretch, load_y, measure_y),
                            _Experiment(shear, load_s, measure_shear)]


class NonlinearSheetCase(_EquilibriumCase):
    """Equibiaxial stress-strain curve of an isotropic S9 sheet up to large strain.

    The boundary is displaced affinely by ``x -> (1 + e) x`` for each strain ``e`` in
    ``strains``; the measured stress is the x-reaction on the right side per unit
    reference length (nominal stress). Targets are the stresses of a reference
    parameter set (e.g. known a3, a4), keyed ``"sigma_0"``, ``"sigma_1"``, ...
    """

    def __init__(self, base: MembraneParams, strains: Sequence[float], *,
                 size=(4.0, 4.0), edge_length=0.5, targets: Mapping | None = None):
        self.base = base
        self.strains = list(strains)
        mesh = sheet(size[0], size[1], edge_length)
        self.mesh = mesh
        X = mesh.vertices
        boundary = np.zeros(mesh.n_vertices, dtype=bool)
        boundary[mesh.boundary_vertices] = True
        clamp = qs.dof_mask(mesh, {"all": "z"})
        clamp[boundary, :2] = True
        problem = qs.make_problem(mesh, base, model=MembraneModel("lim", bending=False),
                                  fixed=clamp)
        right = jnp.asarray(mesh.groups["right"])
        ly = size[1]
        self.experiments = []
        for k, e in enumerate(self.strains):
            disp = np.zeros_like(X)
            disp[:, :2] = e * (X[:, :2] - 0.5 * np.asarray(size))
            load = qs.make_load(problem, displacements=disp)

            def measure(free, params, load=load, key=f"sigma_{k}"):
                x = problem.positions(free, load)
                reaction = jax.grad(problem.full_potential)(x, params, load)
                return {key: jnp.sum(reaction[right, 0]) / ly}

            # start the solver from the affine (exact, uniform) state, not from rest
            self.experiments.append(_Experiment(problem, load, measure,
                                                initial=problem.free_values(X + disp)))
        self.targets = dict(targets or {})


class GasVesicleCase(_EquilibriumCase):
    """Measure E_l (axial stretching, S74) and G (torsion, Fig. S7) of a discrete GV.

    The same measurements as ``experiments/gv_mechanics.py``, written in jnp so the
    adjoint can differentiate them:

    * stretching: total force F = strain x E_l(target) x 2 pi R_0 along +-z on the two
      caps (shares with the force centre on the axis); the axial strain is the
      least-squares slope of z vs z_0 over the middle half of the cylinder minus 1, so
      ``E_l = F / (2 pi R_0 eps_zz)``;
    * torsion: both caps held rigidly and turned by +-theta/2, gamma = R_0 theta /
      H_cyl^0 = strain; the torque of the support forces on the top cap gives
      ``sigma = T / (2 pi R_0^2)`` and ``G = sigma / gamma``.

    Args:
      targets: ``{"E_l", "G"}`` (model units), e.g. from Table S3.
      base: the parameters not fitted (K_a, mu, kappa_b of Table S3).
      edge_length: mesh resolution (the discretisation cost of the fit depends on it).
      strain: the strain both experiments aim at.
    """

    def __init__(self, targets: Mapping, base: MembraneParams, *, diameter=4.0,
                 height=14.3, cone_height=2.1, edge_length=0.8, strain=1e-3):
        self.targets = dict(targets)
        self.base = base
        mesh = gas_vesicle(diameter, height, cone_height, edge_length=edge_length)
        self.mesh = mesh
        model = MembraneModel(elasticity="orthotropic")
        X = mesh.vertices
        r0, hcyl = 0.5 * diameter, height - 2 * cone_height
        cylinder = np.zeros(mesh.n_vertices, dtype=bool)
        cylinder[mesh.groups["cylinder"]] = True
        middle = jnp.asarray(np.flatnonzero(cylinder & (np.abs(X[:, 2]) < hcyl / 4)))
        z0 = jnp.asarray(X[:, 2])[middle]

        free = qs.make_problem(mesh, base, model=model)
        force = strain * self.targets.get("E_l", 1.0) * 2 * np.pi * r0
        load_stretch = qs.make_load(free, forces=qs.axial_cap_forces(mesh, force))

        def measure_stretch(y, params):
            z = free.positions(y, load_stretch)[middle, 2]
            slope = jnp.sum((z0 - z0.mean()) * (z - z.mean())) / jnp.sum((z0 - z0.mean())**2)
            return {"E_l": force / (2 * np.pi * r0) / (slope - 1.0)}

        held = qs.make_problem(mesh, base, model=model,
                               fixed={"cap_top": "xyz", "cap_bottom": "xyz"})
        top, bottom = mesh.groups["cap_top"], mesh.groups["cap_bottom"]
        theta = strain * hcyl / r0
        disp = (qs.rotation_displacements(X, top, theta / 2)
                + qs.rotation_displacements(X, bottom, -theta / 2))
        load_twist = qs.make_load(held, displacements=disp)
        top_j = jnp.asarray(top)

        def measure_twist(y, params):
            x = held.positions(y, load_twist)
            support = jax.grad(held.full_potential)(x, params, load_twist)[top_j]
            torque = jnp.sum(x[top_j, 0] * support[:, 1] - x[top_j, 1] * support[:, 0])
            return {"G": torque / (2 * np.pi * r0**2) / strain}

        self.experiments = [_Experiment(free, load_stretch, measure_stretch),
                            _Experiment(held, load_twist, measure_twist)]


class DynamicShellCase:
    """A membrane-only microbubble ringing down from an inflated start (S81-S84 + drag).

    The stress-free sphere of radius ``radius`` starts inflated by ``inflation`` at rest;
    each vertex has mass ``vertex_mass`` and feels a drag ``-drag * v`` (a viscous
    stand-in for the fluid, deterministic so the loss is smooth). The volume is
    recorded every ``record_every`` steps; the loss is the mean squared relative
    deviation from a target history. The parameters enter the integrator's force
    function as traced values, so the gradient is exact reverse mode through every step.

    Memory: with ``checkpoint=True`` each block of ``record_every`` steps is a
    ``jax.checkpoint``-ed scan, so reverse mode stores one state per block plus one
    block's states while recomputing it (``n_steps/record_every + record_every``
    states, ~2 sqrt(n_steps) when ``record_every ~ sqrt(n_steps)``) instead of all
    ``n_steps`` (:func:`dpdjax.fit.checkpointed_rollout` is the same scheme for a
    rollout without recording).
    """

    def __init__(self, base: MembraneParams, *, radius=4.0, level=2, inflation=0.05,
                 vertex_mass=1.0, drag=0.5, dt=1e-3, n_steps=1000, record_every=10,
                 checkpoint: bool = True, target=None):
        if n_steps % record_every:
            raise ValueError(f"n_steps = {n_steps} must be a multiple of "
                             f"record_every = {record_every}")
        self.base = base
        self.mesh = icosphere(radius, level)
        self.ref = reference_geometry(self.mesh)
        self.model = MembraneModel("lim", bending=True)
        self.x0 = jnp.asarray(self.mesh.vertices * (1.0 + inflation))
        self.masses = jnp.full((self.mesh.n_vertices,), float(vertex_mass))
        self.drag, self.dt = float(drag), float(dt)
        self.n_steps, self.record_every = int(n_steps), int(record_every)
        self.checkpoint = bool(checkpoint)
        self.target = None if target is None else jnp.asarray(target)
        # the target is an argument, not a trace-time constant: set_target() after a
        # first evaluation takes effect
        self._loss_and_grad = jax.jit(jax.value_and_grad(self._loss))
        self._history = jax.jit(self.volume_history)

    def _force_fn(self, params):
        def force(x, v, step, aux):
            return membrane_forces(x, self.ref, params, self.model) - self.drag * v
        return force

    def volume_history(self, values: Mapping):
        """``[n_steps / record_every]`` enclosed volumes along the run."""
        params = params_with(self.base, values)
        force = self._force_fn(params)
        state = integrate.init_state(self.x0, jnp.zeros_like(self.x0), force)

        def step(s):
            return integrate.modified_velocity_verlet_step(s, None, force, self.masses,
                                                           self.dt)[0]

        def record(s, _):
            s = jax.lax.scan(lambda c, _: (step(c), None), s, None,
                             length=self.record_every)[0]
            return s, enclosed_volume(s.positions, self.ref.triangles)

        n_records = self.n_steps // self.record_every
        outer = jax.checkpoint(record) if self.checkpoint else record
        _, volumes = jax.lax.scan(outer, state, None, length=n_records)
        return volumes

    def _loss(self, values, target):
        volumes = self.volume_history(values)
        return jnp.mean((volumes / target - 1.0) ** 2)

    def set_target(self, values: Mapping) -> None:
        """Generate the target history from known parameter values."""
        self.target = self._history({k: jnp.asarray(v) for k, v in values.items()})

    def value_and_grad(self, values: Mapping):
        if self.target is None:
            raise ValueError("DynamicShellCase needs a target history: pass target= or "
                             "call set_target()")
        theta = {k: jnp.asarray(v, jnp.float64) for k, v in values.items()}
        loss, grad = self._loss_and_grad(theta, self.target)
        return float(loss), {k: float(v) for k, v in grad.items()}
