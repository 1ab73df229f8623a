"""Time per membrane force evaluation: autodiff (-jax.grad) vs closed form (S39-S63).

For an EMB icosphere (level 4, 2,562 vertices) and the default GV (~2,480 vertices),
float32 and float64, per term and total. Every function is jit-compiled, warmed up, and
timed with ``block_until_ready`` over ``--repeats`` calls; the table reports medians
(and the interquartile spread in brackets, as a noise indicator).

Usage::

    .venv/bin/python experiments/bench_membrane.py [--repeats 50] [--meshes emb gv]

The positions are the reference mesh randomly deformed (as in the tests), so nothing
is at a special point (zero strain). The last column is the relative L2 error of each
path against the float64 autodiff force: in float32 the closed-form Kantor force is
10-100x less accurate, because S60-S63 divide dcos(theta)/dx by sin(theta), which is
~1e-6 on the most nearly flat pairs of these meshes (see closed_form's docstring).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import jax

jax.config.update("jax_enable_x64", True)   # float64 runs; float32 inputs stay float32

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from dpdjax import membrane as mb  # noqa: E402
from dpdjax.membrane import closed_form as cf  # noqa: E402
from dpdjax.mesh.generators import gas_vesicle, icosphere  # noqa: E402

PARAMS = mb.MembraneParams(area_modulus=50.0, shear_modulus=10.0, a3=-2.0, a4=8.0,
                           b1=0.7, b2=0.75, longitudinal_shear=25.0,
                           anisotropic_stiffness=15.0, bending=7.0,
                           area_penalty=100.0, volume_penalty=200.0)
TOTAL = mb.MembraneModel(elasticity="orthotropic", bending=True, hold_axis=True,
                         area_penalty=True, volume_penalty=True)


def _grad_force(energy, **kw):
    return jax.jit(lambda x, ref, p: -jax.grad(energy)(x, ref, p, **kw))


def _penalties_energy(x, ref, p):
    return mb.area_penalty(x, ref, p) + mb.volume_penalty(x, ref, p)


def _penalties_closed(x, ref, p):
    return cf.area_penalty_forces(x, ref, p) + cf.volume_penalty_forces(x, ref, p)


TERMS = {
    # name: (autodiff force, closed-form force)
    "lim (S9)": (_grad_force(mb.lim_energy), jax.jit(cf.lim_forces)),
    "anisotropic (S14-S9, held m)": (_grad_force(mb.anisotropic_energy, hold_axis=True),
                                     jax.jit(cf.anisotropic_forces)),
    "kantor (S33)": (_grad_force(mb.kantor_energy), jax.jit(cf.kantor_forces)),
    "penalties (A, V)": (_grad_force(_penalties_energy), jax.jit(_penalties_closed)),
    "total": (jax.jit(lambda x, r, p: mb.membrane_forces(x, r, p, TOTAL)),
              jax.jit(lambda x, r, p: cf.closed_form_forces(x, r, p, TOTAL))),
}


def _cast(tree, dtype):
    """Cast every floating leaf of a pytree (Reference, params) to ``dtype``."""
    def cast(leaf):
        leaf = jnp.asarray(leaf)
        return leaf.astype(dtype) if jnp.issubdtype(leaf.dtype, jnp.floating) else leaf
    return jax.tree_util.tree_map(cast, tree)


CALLS_PER_SAMPLE = 5
"""Calls timed together per sample (amortises the timer; a sample is their mean)."""


def _interleaved_seconds(fns, args, repeats):
    """Median and IQR of seconds per call of each of ``fns``, sampled alternately.

    The machine is shared, so load changes during a run; alternating the functions
    sample by sample exposes both to the same load and keeps their ratio meaningful.
    """
    for fn in fns:
        for _ in range(4):                # compile + warm-up
            jax.block_until_ready(fn(*args))
    samples = [[] for _ in fns]
    for _ in range(repeats):
        for fn, times in zip(fns, samples):
            start = time.perf_counter()
            for _ in range(CALLS_PER_SAMPLE):
                out = fn(*args)
            jax.block_until_ready(out)
            times.append((time.perf_counter() - start) / CALLS_PER_SAMPLE)
    result = []
    for times in samples:
        q1, median, q3 = statistics.quantiles(times, n=4)
        result.append((median, q3 - q1))
    return result


def _case(kind):
    mesh = icosphere(4.0, 4) if kind == "emb" else gas_vesicle()
    ref = mb.reference_geometry(mesh)
    rng = np.random.default_rng(0)
    stretch = np.eye(3) + 0.05 * rng.uniform(-1.0, 1.0, size=(3, 3))
    edge = float(np.mean(np.asarray(ref.edge_length)))
    x = mesh.vertices @ stretch.T + 0.05 * edge * rng.normal(size=mesh.vertices.shape)
    return mesh, ref, x


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--meshes", nargs="+", default=["emb", "gv"])
    parser.add_argument("--dtypes", nargs="+", default=["float32", "float64"])
    args = parser.parse_args()
    print(f"jax {jax.__version__}, backend {jax.default_backend()}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}, "
          f"median of {args.repeats} samples of {CALLS_PER_SAMPLE} calls, autodiff and "
          f"closed form alternating (IQR in brackets)\n")
    print("| mesh | dtype | term | autodiff (ms) | closed form (ms) | autodiff / closed "
          "| error vs float64 (autodiff, closed) |")
    print("|---|---|---|---|---|---|---|")
    for kind in args.meshes:
        mesh, ref64, x64 = _case(kind)
        terms = dict(TERMS)
        for dtype_name in args.dtypes:
            dtype = jnp.dtype(dtype_name)
            ref, params = _cast(ref64, dtype), _cast(PARAMS, dtype)
            x = jnp.asarray(x64, dtype=dtype)
            for term, (auto_fn, closed_fn) in terms.items():
                f_auto, f_closed = auto_fn(x, ref, params), closed_fn(x, ref, params)
                assert f_auto.dtype == dtype and f_closed.dtype == dtype, (
                    f_auto.dtype, f_closed.dtype)
                exact = TERMS[term][0](jnp.asarray(x64), ref64, PARAMS)
                errors = [float(jnp.linalg.norm(f - exact) / jnp.linalg.norm(exact))
                          for f in (f_auto, f_closed)]
                assert max(errors) < (1e-2 if dtype == jnp.float32 else 1e-9), (term, errors)
                (t_auto, s_auto), (t_closed, s_closed) = _interleaved_seconds(
                    (auto_fn, closed_fn), (x, ref, params), args.repeats)
                print(f"| {kind} ({mesh.n_vertices} v) | {dtype_name} | {term} "
                      f"| {1e3 * t_auto:.3f} [{1e3 * s_auto:.3f}] "
                      f"| {1e3 * t_closed:.3f} [{1e3 * s_closed:.3f}] "
                      f"| {t_auto / t_closed:.2f} "
                      f"| {errors[0]:.1e}, {errors[1]:.1e} |", flush=True)
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
