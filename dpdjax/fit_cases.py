"""Simulated experiments whose outcome is differentiable in the membrane parameters.

Each case turns named parameters (`MembraneParams` field names, e.g. ``area_modulus``)
into a loss and its gradient (``value_and_grad(values) -> (loss, {name: dloss/dname})``),
ready for `dpdjax.fit.minimize`; ``measure(values)`` gives the measured quantities.

* `SheetCase` (S3.1): stretch a flat sheet (m = e_x) along x and y by consistent edge
  tractions and shear it by an affine boundary displacement; measure E_l, nu_lt, E_t and
  G as the SI does (strains from the side positions, shear stress from the reaction on
  the top side).
* `NonlinearSheetCase`: an equibiaxial large-strain stress-strain curve of an isotropic
  S9 sheet, to fit the nonlinear a3, a4 (equibiaxial strain has beta = 0, so the curve
  probes K_a, a3, a4 only).
* `GasVesicleCase` (S3.3): stretch a GV along its axis (S74) and twist its ends by
  +-theta/2 (Fig. S7), measuring E_l and G as `dpdjax.mechanics.gv` does.

  These three are quasi-static: each experiment is an equilibrium of `dpdjax.quasistatic`
  and its gradient is the adjoint of that equilibrium
  (`dpdjax.fit.make_equilibrium_gradient`, one sparse LU solve), never an unrolled
  minimiser. They need float64 (``jax.config.update("jax_enable_x64", True)`` before
  building a case): the small-strain loads sit ~1e6 above the float64 force round-off
  and would be lost in float32's; a case refuses to build without it.
* `CollapseCase` (issue 19): the collapse pressure of GVs of several diameters
  against a law p_c(d) (default Bright & Walsby's), loss sum (ln p_c / target)^2; the
  gradient by implicit differentiation of each critical point
  (`dpdjax.mechanics.collapse.critical_sensitivities`).
* `DynamicShellCase`: a shell in DPD water (the coupled run, `dpdjax.runner`) under a
  ``pressure`` load; the loss compares its volume, averaged over a time window and an
  ensemble of seeds, with the same observable measured with other seeds at the target
  parameters. Gradient: the fluctuation formula of the time average (the trajectory
  derivative, `dpdjax.simulate.rollout`, diverges on this system's chaos). It runs in
  the config's ``run.dtype``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse.linalg

from . import elastic, quasistatic as qs
from .fit import make_equilibrium_gradient
from .geometry import enclosed_volume
from .mechanics import collapse, gv as gv_mechanics, shells
from .membrane import MembraneModel, MembraneParams
from .mesh import gas_vesicle, sheet

__all__ = ["SheetCase", "NonlinearSheetCase", "GasVesicleCase", "CollapseCase",
           "DynamicShellCase",
           "params_with", "require_x64", "sheet_moduli_for"]


def require_x64(what: str) -> None:
    """Raise unless jax computes in float64 (the quasi-static cases' precondition).

    Raises:
      RuntimeError: ``jax_enable_x64`` is off, naming the call that turns it on.
    """
    if not jax.config.jax_enable_x64:
        raise RuntimeError(
            f"{what}: needs float64, and jax is in float32 (jax_enable_x64 is off); call "
            'jax.config.update("jax_enable_x64", True) at the start of the program, '
            "before any array is made")


def params_with(base: MembraneParams, values: Mapping) -> MembraneParams:
    """``base`` with the named fields replaced (values may be traced), in float64."""
    require_x64("fit_cases.params_with")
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
        require_x64("SheetCase")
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
        stretch = qs.make_problem(mesh, model=model, axis=axis, fixed={"all": "z"},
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
        shear = qs.make_problem(mesh, model=model, axis=axis, fixed=clamp)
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
        require_x64("NonlinearSheetCase")
        self.base = base
        self.strains = list(strains)
        mesh = sheet(size[0], size[1], edge_length)
        self.mesh = mesh
        X = mesh.vertices
        boundary = np.zeros(mesh.n_vertices, dtype=bool)
        boundary[mesh.boundary_vertices] = True
        clamp = qs.dof_mask(mesh, {"all": "z"})
        clamp[boundary, :2] = True
        problem = qs.make_problem(mesh, model=MembraneModel("lim", bending=False),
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

    The same measurements as `dpdjax.mechanics.gv`, written in jnp so the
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
        require_x64("GasVesicleCase")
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

        free = qs.make_problem(mesh, model=model)
        force = strain * self.targets.get("E_l", 1.0) * 2 * np.pi * r0
        load_stretch = qs.make_load(free, forces=qs.axial_cap_forces(mesh, force))

        def measure_stretch(y, params):
            z = free.positions(y, load_stretch)[middle, 2]
            slope = jnp.sum((z0 - z0.mean()) * (z - z.mean())) / jnp.sum((z0 - z0.mean())**2)
            return {"E_l": force / (2 * np.pi * r0) / (slope - 1.0)}

        held = qs.make_problem(mesh, model=model,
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


class CollapseCase:
    """Fit the GV wall so that its collapse pressure follows a law p_c(d).

    Args:
      targets: ``{"<d>": p_c in MPa}`` by diameter in nm (empty: Bright & Walsby's law
        at ``diameters``).
      base: the wall's parameters not fitted (default Table S3's,
        :func:`~dpdjax.mechanics.collapse.gv_wall`).
      diameters: the GV diameters (nm) when ``targets`` is empty.
      edge_length: the mesh edge at d = 140 nm (r_c), scaled with d.
      height_nm, cone_height_nm: the GVs' height and cone height.
    """

    def __init__(self, targets: Mapping, base: MembraneParams, *,
                 diameters=(85.0, 100.0, 140.0, 200.0, 250.0), edge_length=0.8,
                 height_nm=500.0, cone_height_nm=75.0):
        require_x64("CollapseCase")
        self.base = base
        if targets:
            self.targets = {float(d): float(p) for d, p in targets.items()}
        else:
            self.targets = {float(d): float(collapse.bright_walsby(d)) for d in diameters}
        self.shells = {}
        for d in self.targets:
            geo, _ = collapse.gv_wall(d, height_nm, cone_height_nm)
            mesh = gas_vesicle(geo["diameter"], geo["height"], geo["cone_height"],
                               edge_length=edge_length * d / 140.0)
            problem = qs.make_problem(mesh, model=gv_mechanics.MODEL)
            self.shells[d] = {"problem": problem, "geometry": geo}

    def _points(self, values: Mapping) -> dict:
        params = params_with(self.base, values)
        points = {}
        for d, shell in self.shells.items():
            # Donnell's estimate at these parameters (the solver stays within 0.6-3x of
            # it): a warm start from the previous p_c fails after a long step in theta
            geo = shell["geometry"]
            guess = shells.donnell_buckling_pressure(params, geo["radius"],
                                                     geo["cylinder_height"])["pressure"]
            point = collapse.critical_pressure(shell["problem"], params, guess)
            points[d] = (point, params)
        return points

    def measure(self, values: Mapping) -> dict:
        """``{"p_c_<d>nm": MPa}``."""
        return {f"p_c_{d:g}nm": collapse.to_mpa(pt.pressure)
                for d, (pt, _) in self._points(values).items()}

    def value_and_grad(self, values: Mapping):
        """``(sum_d ln(p_c / target)^2, {name: dloss/dname})``."""
        total, grad = 0.0, {k: 0.0 for k in values}
        for d, (point, params) in self._points(values).items():
            residual = math.log(collapse.to_mpa(point.pressure) / self.targets[d])
            total += residual**2
            sens = collapse.critical_sensitivities(
                self.shells[d]["problem"], params, point)["d_pressure_d_params"]
            for k in values:
                grad[k] += 2.0 * residual * getattr(sens, k) / point.pressure
        return total, grad


class DynamicShellCase:
    """A shell in DPD water under a pressure ramp (the coupled run: S9/S33 shell, gas and
    water beads, S79-S84, a_ww(t) of S4.4): membrane parameters from its loaded volume.

    The run of the coupled config (``config``: a `dpdjax.config.Config` or a path, with a
    ``pressure`` load) is made for every seed of an ensemble, all from one start (the
    builder's, relaxed around the fixed shell), as replicas of one `dpdjax.driver.Driver`;
    the observable is the shell volume averaged over the samples after ``average_from``
    (tau), when the load is on and the shell has settled, and over the seeds. The target
    is the same observable of the same system at the target parameters with *other*
    seeds (``target_seeds``): an experiment measured with its own thermal noise. The loss
    is ``(<V> / <V>_target - 1)^2``.

    Gradient. The trajectory derivative (``jax.grad`` through `dpdjax.simulate.rollout`)
    is exact for one trajectory but useless here: this system's trajectories diverge at
    a rate of ~70 / tau (measured: at dt = 5e-4 the reverse-mode derivative of the mean
    volume over 2,000 steps is 1e29, against an ensemble response of ~0.015 per unit of
    K_a), while the volume takes ~0.3 tau to respond to the load. A time average over
    a stationary state is instead differentiated by the fluctuation formula of the
    canonical ensemble that the DPD thermostat samples, for any parameter theta of the
    potential energy (here the membrane energy U):

        d<V>/d theta = -(1 / k_BT) (<V dU/d theta> - <V> <dU/d theta>),

    estimated from the same samples (``dU/d theta`` by ``jax.grad`` of the S9/S33
    energy with respect to `MembraneParams` at each sample). It needs no backward pass
    and its error falls as 1/sqrt(samples); it assumes the averaging window is
    stationary (``average_from`` after the ramp and the shell's settling).

    Args:
      config: the coupled run (its ``run.steps``, ``run.dt``, loads, shell).
      seeds, target_seeds: noise seeds of the model and of the target ensembles.
      average_from: start of the averaging window (tau).
      sample_every: steps between volume samples.
      base: membrane parameters (default: the config's shell); ``values`` replace fields.
    """

    def __init__(self, config, *, seeds: Sequence[int] = (0, 1, 2, 3),
                 target_seeds: Sequence[int] = (100, 101, 102, 103),
                 average_from: float = 0.5, sample_every: int = 10,
                 base: MembraneParams | None = None):
        from . import config as configlib
        from .driver import Driver
        from .runner import MAX_STEP_DISPLACEMENT, Job, build
        from .simulate import cast_params
        from .system import build_system

        cfg = config if isinstance(config, configlib.Config) else configlib.load_config(
            config)
        if cfg.system.shell == "none" or not any(
                load.type == "pressure" for load in cfg.loads):
            raise ValueError("case.system: needs a shell and a pressure load; allowed: a "
                             "coupled config with [[load]] type = \"pressure\"")
        self.config = cfg
        self.seeds, self.target_seeds = tuple(seeds), tuple(target_seeds)
        if len(set(self.seeds) & set(self.target_seeds)):
            raise ValueError("case.target_seeds: shares seeds with case.seeds; allowed: "
                             "disjoint seeds (the target is an independent measurement)")
        self.dt = float(cfg.run.dt)
        self.n_steps = int(cfg.run.steps)
        chunk = int(cfg.run.chunk_steps)
        if self.n_steps % chunk or chunk % sample_every:
            raise ValueError(f"run.steps: {self.n_steps}, run.chunk_steps: {chunk}; "
                             "allowed: steps a multiple of chunk_steps, itself a multiple "
                             f"of case.sample_every = {sample_every}")
        times = self.dt * sample_every * (np.arange(self.n_steps // sample_every) + 1)
        self.window = times >= float(average_from)
        if self.window.sum() < 2:
            raise ValueError(f"case.average_from: {average_from}; allowed: below the run's "
                             f"length {self.n_steps * self.dt:g} tau by two samples")
        self.kT = float(cfg.system.kT)
        system, x, v = build_system(cfg)
        if cfg.run.equilibrate_steps > 0:
            x = Job(system).relax_fluid(x)
        self.system = system
        self.x = jnp.asarray(x, system.dtype)
        self.v = jnp.asarray(v, system.dtype)
        self.sim, self.params = build(system, sample_every, sample=self._sample)
        self.base = self.params.membrane if base is None else cast_params(base, system.dtype)
        self._drivers = {n: Driver(self.sim, chunk, MAX_STEP_DISPLACEMENT, replicas=n)
                         for n in {len(self.seeds), len(self.target_seeds)}}
        self.model = system.shell.model
        self.target = None
        self.targets: dict = {}

    def _sample(self, params, state):
        from .membrane import membrane_energy

        vertices = self.sim.shell_vertices(state.positions)
        ref = params.reference

        def energy(membrane):
            return membrane_energy(vertices, ref, membrane, self.model)

        return {"volume": enclosed_volume(vertices, ref.triangles),
                "energy_derivative": jax.grad(energy)(params.membrane)}

    def measure(self, values: Mapping, seeds: Sequence[int] | None = None) -> dict:
        """Ensemble run at ``values``: the mean volume over the window and seeds, its
        standard error (from the per-seed means), and ``d<V>/d theta`` of every membrane
        parameter by the fluctuation formula."""
        from .driver import broadcast
        from .simulate import cast_params

        seeds = self.seeds if seeds is None else tuple(seeds)
        driver = self._drivers[len(seeds)]
        membrane = cast_params(self.base._replace(**{k: float(v) for k, v in values.items()}),
                               self.system.dtype)
        params = broadcast(self.params.replace(membrane=membrane), len(seeds))
        r = len(seeds)
        state = driver.init(params, jnp.broadcast_to(self.x, (r,) + self.x.shape),
                            jnp.broadcast_to(self.v, (r,) + self.v.shape),
                            seed=np.asarray(seeds))
        _, samples = driver.run(params, state, self.n_steps)
        volume = np.asarray(samples["volume"])[:, self.window]            # [seeds, t]
        mean = float(volume.mean())
        per_seed = volume.mean(1)
        out = {"volume": mean, "volume_per_seed": per_seed.tolist(),
               "volume_error": float(per_seed.std(ddof=1) / np.sqrt(r)) if r > 1 else
               float("nan"), "samples": int(volume.size), "derivative": {}}
        for name, d in samples["energy_derivative"]._asdict().items():
            d = np.asarray(d)[:, self.window]
            out["derivative"][name] = float(-np.mean((volume - mean) * (d - d.mean()))
                                            / self.kT)
        return out

    def set_target(self, values: Mapping) -> None:
        """The target: the observable at ``values`` measured with ``target_seeds``."""
        measured = self.measure(values, self.target_seeds)
        self.target = measured["volume"]
        self.targets = {"volume": measured["volume"]}
        self.target_measurement = measured

    def value_and_grad(self, values: Mapping):
        if self.target is None:
            raise ValueError("DynamicShellCase needs a target: call set_target()")
        m = self.measure(values)
        residual = m["volume"] / self.target - 1.0
        grad = {k: 2.0 * residual / self.target * m["derivative"][k] for k in values}
        return float(residual ** 2), grad
