"""Loads on a coupled run, composable: any number of ``[[load]]`` tables in a config.

* **Pressure** by the water-water repulsion ``a_ww(t)`` (S4.4): `PressureSchedule`
  (``ramp``, ``step``, ``sinusoid`` for an ultrasound-like drive). ``a_ww`` is set at
  every step inside the compiled chunk (`PressureSchedule.at_step`, called by
  `dpdjax.simulate`): the force of step ``n`` uses ``a_ww(n dt)``. The schedule is a
  function of the step only, so a restart replays it exactly. The measured pressure is
  compared with the Groot-Warren equation of state `eos_pressure` (``p = rho k_BT +
  alpha a rho^2``, Fig. S9).
* **Forces on vertex groups**, pure ``jnp`` functions of the unwrapped shell vertices,
  added to the membrane force inside the compiled step:

  - `Tweezers` (S3.2): ``-F_tot`` spread evenly over one pole patch and ``+F_tot`` over
    the other, along an axis (S65: D = D_0 - F_tot / (2 pi mu)). Default patches: the
    ``fraction`` of vertices furthest along -axis and +axis, standing in for the
    attached silica beads.
  - `Torsion` (S3.3): each end group is held by springs (``stiffness`` per vertex) at
    its stress-free shape rotated by ``-theta/2`` (bottom) and ``+theta/2`` (top) about
    the axis through the group's current centroid. The springs' net force on a group is
    zero (a pure couple); the torques needed to sustain the twist are observables
    (``torque_bottom``, ``torque_top``), giving ``sigma_phi r`` of Fig. S7.
  - `ConstantForce`: a total force spread evenly over a group.
  - `ScheduledLoad`: a `Tweezers` or `ConstantForce` whose magnitude follows a
    `ForceSchedule` in the step (levels joined by linear or smooth ramps), e.g. the
    force staircase of ``experiments/dynamic_mechanics.py``.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from dpdjax._pytree import dataclass_pytree as _pytree
from dpdjax.dpd.species import DPDParameters

__all__ = [
    "GROOT_WARREN_ALPHA",
    "PressureSchedule",
    "eos_pressure",
    "with_water_repulsion",
    "Tweezers",
    "Torsion",
    "ConstantForce",
    "ForceSchedule",
    "ScheduledLoad",
    "make_loads",
    "pole_groups",
]

# Groot & Warren (1997), fit of the DPD equation of state for rho > 2 (DESIGN.md: the fit
# is approximate; at a = 25, rho = 3 careful runs give 23.64 against 23.73 from it).
GROOT_WARREN_ALPHA = 0.101


def eos_pressure(a_ww, density, kT=1.0, alpha=GROOT_WARREN_ALPHA):
    """Groot-Warren equation of state ``p = rho k_BT + alpha a rho^2`` (main text Eq. 5)."""
    return density * kT + alpha * a_ww * density**2


@dataclasses.dataclass(frozen=True)
class PressureSchedule:
    """``a_ww(t)`` of S4.4. Times in tau.

    A pytree: the numbers are leaves (a gradient flows to ``a_end``, the ramp amplitude;
    a sweep can ``vmap`` over ``period``), the shape of the schedule is static.

    Attributes:
      schedule: ``"ramp"`` (``a_start`` until ``t_start``, linear to ``a_end`` at
        ``t_end``, then ``a_end``), ``"step"`` (``a_start`` before ``t_start``, ``a_end``
        from it) or ``"sinusoid"`` (``a_start + amplitude sin(2 pi (t - t_start) /
        period)`` from ``t_start``).
    """

    schedule: str
    a_start: float = 25.0
    a_end: float | None = None
    amplitude: float | None = None
    period: float | None = None
    t_start: float = 0.0
    t_end: float | None = None

    def a_ww(self, t):
        """``a_ww`` at time ``t`` (a float, or a traced scalar inside the compiled step)."""
        t = jnp.asarray(t)
        before = jnp.asarray(self.a_start, t.dtype)
        if self.schedule == "step":
            return jnp.where(t < self.t_start, before, jnp.asarray(self.a_end, t.dtype))
        if self.schedule == "ramp":
            u = jnp.clip((t - self.t_start) / (self.t_end - self.t_start), 0.0, 1.0)
            return before + u * (self.a_end - self.a_start)
        phase = 2.0 * math.pi * (t - self.t_start) / self.period
        return jnp.where(t < self.t_start, before, before + self.amplitude * jnp.sin(phase))

    def at_step(self, params: DPDParameters, step, dt) -> DPDParameters:
        """``params`` with ``a_ww`` at ``t = step dt`` (traced inside the compiled step;
        a function of the step alone, so a restart or a replay reproduces it)."""
        dtype = params.conservative.dtype
        t = jnp.asarray(step, dtype) * jnp.asarray(dt, dtype)
        return with_water_repulsion(params, self.a_ww(t))


_pytree(PressureSchedule, ["schedule"])


def with_water_repulsion(params: DPDParameters, a_ww: float) -> DPDParameters:
    """The same parameters with ``a_ww`` replaced (a new pytree, same structure)."""
    w = params.index("water")
    table = params.conservative.at[w, w].set(jnp.asarray(a_ww, params.conservative.dtype))
    return dataclasses.replace(params, conservative=table)


def pole_groups(vertices: np.ndarray, axis, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """The ``fraction`` of vertices furthest along ``-axis`` and ``+axis`` (at least one)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    projection = (vertices - vertices.mean(0)) @ axis
    k = max(1, int(round(fraction * len(vertices))))
    order = np.argsort(projection, kind="stable")
    return np.sort(order[:k]), np.sort(order[-k:])


def _indices(group) -> tuple[int, ...]:
    """A vertex group as a static (hashable) tuple of ints."""
    return tuple(int(i) for i in np.asarray(group).ravel())


def _spread(n_vertices: int, index: tuple, total: jax.Array) -> jax.Array:
    return jnp.zeros((n_vertices, 3), total.dtype).at[jnp.asarray(index)].add(
        total / len(index))


def _unit(axis, dtype):
    axis = jnp.asarray(axis, dtype)
    return axis / jnp.linalg.norm(axis)


# Vertex loads are pytrees: the vertex groups are static (they fix the shapes), the
# magnitudes, axes and reference shapes are leaves of the run's parameters
# (`dpdjax.simulate.Params.loads`), differentiable and sweepable like any other.


@dataclasses.dataclass(frozen=True, eq=False)
class Tweezers:
    """Opposite forces ``-F axis`` on ``bottom`` and ``+F axis`` on ``top`` (S3.2)."""

    bottom: tuple
    top: tuple
    force: float
    axis: np.ndarray

    def forces(self, vertices: jax.Array, step) -> jax.Array:
        total = jnp.asarray(self.force, vertices.dtype) * _unit(self.axis, vertices.dtype)
        n = vertices.shape[0]
        return _spread(n, self.top, total) - _spread(n, self.bottom, total)

    def observe(self, vertices: jax.Array) -> dict:
        axis = _unit(self.axis, vertices.dtype)
        top = jnp.mean(vertices[jnp.asarray(self.top)], 0)
        bottom = jnp.mean(vertices[jnp.asarray(self.bottom)], 0)
        return {"pole_distance": jnp.dot(top - bottom, axis)}


_pytree(Tweezers, ["bottom", "top"])


def _rotation(axis: jax.Array, angle) -> jax.Array:
    """Rodrigues' rotation matrix (traceable: ``angle`` and ``axis`` may be leaves)."""
    a = axis / jnp.linalg.norm(axis)
    zero = jnp.zeros((), a.dtype)
    k = jnp.array([[zero, -a[2], a[1]], [a[2], zero, -a[0]], [-a[1], a[0], zero]])
    return jnp.eye(3, dtype=a.dtype) + jnp.sin(angle) * k + (1 - jnp.cos(angle)) * (k @ k)


@dataclasses.dataclass(frozen=True, eq=False)
class Torsion:
    """Ends twisted by ``-theta/2`` (bottom) and ``+theta/2`` (top) about ``axis`` (S3.3).

    Attributes:
      bottom, top: vertex indices of the two ends (static).
      reference: ``[n, 3]`` stress-free vertex positions.
      angle: total twist theta (radians).
      stiffness: spring constant per held vertex (k_BT / r_c^2).
      axis: twist axis (unit).
    """

    bottom: tuple
    top: tuple
    reference: np.ndarray
    angle: float
    stiffness: float
    axis: np.ndarray

    def _targets(self, vertices, index, sign):
        dtype = vertices.dtype
        ref = jnp.asarray(self.reference, dtype)[jnp.asarray(index)]
        rotation = _rotation(jnp.asarray(self.axis, dtype),
                             sign * 0.5 * jnp.asarray(self.angle, dtype))
        rotated = (ref - ref.mean(0)) @ rotation.T
        x = vertices[jnp.asarray(index)]
        return x, jnp.mean(x, 0) + rotated

    def _spring(self, vertices, index, sign):
        x, target = self._targets(vertices, index, sign)
        return x, -jnp.asarray(self.stiffness, vertices.dtype) * (x - target)

    def forces(self, vertices: jax.Array, step) -> jax.Array:
        out = jnp.zeros_like(vertices)
        for index, sign in ((self.bottom, -1.0), (self.top, 1.0)):
            _, f = self._spring(vertices, index, sign)
            out = out.at[jnp.asarray(index)].add(f)
        return out

    def observe(self, vertices: jax.Array) -> dict:
        axis = _unit(self.axis, vertices.dtype)
        out = {}
        for name, index, sign in (("bottom", self.bottom, -1.0), ("top", self.top, 1.0)):
            x, f = self._spring(vertices, index, sign)
            arm = x - jnp.mean(x, 0)
            out[f"torque_{name}"] = jnp.sum(jnp.cross(arm, f) @ axis)
        return out


_pytree(Torsion, ["bottom", "top"])


@dataclasses.dataclass(frozen=True, eq=False)
class ConstantForce:
    """A total force ``force [3]`` spread evenly over the vertices ``group``."""

    group: tuple
    force: np.ndarray

    def forces(self, vertices: jax.Array, step) -> jax.Array:
        return _spread(vertices.shape[0], self.group, jnp.asarray(self.force, vertices.dtype))

    def observe(self, vertices: jax.Array) -> dict:
        return {}


_pytree(ConstantForce, ["group"])


# A smooth ramp s(u) = (1 - cos(pi u)) / 2 has a continuous rate at both ends: it excites
# a shell's slow modes far less than a linear ramp, and a step rings them (the GV's axial
# mode, period ~0.03 tau, decay 0.1-0.3 tau, measured in experiments/dynamic_mechanics.py).
RAMP_SHAPES = ("smooth", "linear")


@dataclasses.dataclass(frozen=True)
class ForceSchedule:
    """A dimensionless magnitude ``m(step)``: ``levels[0]``, then from ``levels[k-1]`` to
    ``levels[k]`` over ``ramps[k-1] = (first, last)`` steps, held between ramps.

    ``m(step) = levels[0] + sum_k (levels[k] - levels[k-1]) s(u_k)``, ``u_k = clip((step
    - first) / (last - first), 0, 1)``, ``s(u) = u`` (``"linear"``) or ``(1 - cos(pi u)) /
    2`` (``"smooth"``). In steps, not tau, as the loads' ``forces(vertices, step)``: a
    function of the step alone, so a restart replays it exactly.

    A pytree: the ``levels`` are leaves (differentiable, sweepable), the ramps' steps and
    the shape static.
    """

    levels: tuple
    ramps: tuple = ()
    shape: str = "smooth"

    def __post_init__(self):
        if self.shape not in RAMP_SHAPES:
            raise ValueError(f"ForceSchedule.shape: {self.shape!r}; allowed: "
                             f"{', '.join(RAMP_SHAPES)}")
        if len(self.ramps) != len(self.levels) - 1:
            raise ValueError(f"ForceSchedule.ramps: {len(self.ramps)} ramp(s) for "
                             f"{len(self.levels)} levels; allowed: one ramp between two "
                             "levels")
        ends = [s for ramp in self.ramps for s in ramp]
        if any(b <= a for a, b in zip(ends, ends[1:])):
            raise ValueError(f"ForceSchedule.ramps: {list(self.ramps)}; allowed: ramps "
                             "(first, last) with first < last, in order, not overlapping")

    def at(self, step, dtype=None) -> jax.Array:
        """``m(step)`` (``step`` may be traced; ``dtype`` defaults to jax's float)."""
        step = jnp.asarray(step).astype(dtype or jnp.result_type(float))
        total = jnp.asarray(self.levels[0], step.dtype)
        for (first, last), low, high in zip(self.ramps, self.levels[:-1], self.levels[1:]):
            u = jnp.clip((step - first) / (last - first), 0.0, 1.0)
            if self.shape == "smooth":
                u = 0.5 * (1.0 - jnp.cos(jnp.pi * u))
            total = total + (high - low) * u
        return total


_pytree(ForceSchedule, ["ramps", "shape"])


@dataclasses.dataclass(frozen=True, eq=False)
class ScheduledLoad:
    """A force load scaled by a schedule: ``schedule.at(step) x load.forces(...)``.

    ``load`` is a `Tweezers` or a `ConstantForce` (forces proportional to their
    ``force``); the schedule's levels are multiples of that force (levels ``(0, 0.5, 1)``
    take a `Tweezers` of ``force = F`` from 0 to F/2 to F). Observables are the load's.
    A pytree of the two pytrees.
    """

    load: Tweezers | ConstantForce
    schedule: ForceSchedule

    def __post_init__(self):
        if isinstance(self.load, (Torsion, ScheduledLoad)):
            raise TypeError(f"ScheduledLoad.load: {type(self.load).__name__}; allowed: "
                            "Tweezers, ConstantForce (forces proportional to a magnitude)")

    def forces(self, vertices: jax.Array, step) -> jax.Array:
        return self.schedule.at(step, vertices.dtype) * self.load.forces(vertices, step)

    def observe(self, vertices: jax.Array) -> dict:
        return self.load.observe(vertices)


_pytree(ScheduledLoad, [])


def _group(mesh, name: str, where: str) -> np.ndarray:
    if name not in mesh.groups:
        raise ValueError(f"{where}: unknown vertex group {name!r}; allowed: "
                         f"{', '.join(sorted(mesh.groups))}")
    return np.asarray(mesh.groups[name])


def make_loads(config, shell) -> tuple[PressureSchedule | None, list]:
    """The pressure schedule (or None) and the vertex loads of a config.

    Args:
      config: a validated `dpdjax.config.Config`.
      shell: the system's `dpdjax.system.ShellModel` (None for pure water).

    Raises:
      ValueError: two pressure loads, or a group that the mesh does not have.
    """
    pressure, loads = None, []
    for n, load in enumerate(config.loads):
        where = f"load[{n}]"
        if load.type == "pressure":
            if pressure is not None:
                raise ValueError(f"{where}.type: a second pressure load; allowed: one")
            pressure = PressureSchedule(load.schedule, load.a_start, load.a_end,
                                        load.amplitude, load.period, load.t_start, load.t_end)
            continue
        mesh = shell.mesh
        if load.type == "force":
            loads.append(ConstantForce(_indices(_group(mesh, load.group, f"{where}.group")),
                                       np.asarray(load.force, float)))
            continue
        axis = np.asarray(load.axis, float)
        if load.type == "tweezers" and load.groups is None:
            bottom, top = pole_groups(mesh.vertices, axis, load.fraction)
        else:
            if len(load.groups) != 2:
                raise ValueError(f"{where}.groups: {list(load.groups)}; allowed: two group "
                                 "names")
            bottom, top = (_group(mesh, g, f"{where}.groups") for g in load.groups)
        if load.type == "tweezers":
            loads.append(Tweezers(_indices(bottom), _indices(top), float(load.force), axis))
        else:
            loads.append(Torsion(_indices(bottom), _indices(top), np.asarray(mesh.vertices),
                                 float(load.angle), float(load.stiffness),
                                 axis / np.linalg.norm(axis)))
    return pressure, loads
