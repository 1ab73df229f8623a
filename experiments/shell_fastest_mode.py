"""The fastest vibration of each config's shell: the time-step bounds it sets (issue 14).

For the shell of each coupled config, the largest eigenvalue of the autodiff Hessian of
the membrane energy (S9 or S14, plus S33) at the stress-free mesh
(`dpdjax.eigenmodes.stiffness`), divided by the vertex mass the simulation uses
(`dpdjax.system`: rho_s h A / N_v, the same for every vertex), gives omega_max. It sets:

* the velocity-Verlet stability limit of a step that integrates the membrane force,
  ``dt < 2 / omega_max`` (S81-S84 single step, or the inner step of
  ``run.substeps``);
* the impulse scheme's first resonance, an outer step near half the fastest period,
  ``dt ~ pi / omega_max`` (and its multiples), where the slow kicks can pump the mode.

Run::

    python experiments/shell_fastest_mode.py [configs/emb_level3.toml configs/emb.toml ...]

Prints a table and writes ``out/shell_fastest_mode.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEFAULT = ["configs/small_emb.toml", "configs/emb_level3.toml", "configs/emb.toml",
           "configs/gv.toml", "configs/dynamic_emb_soft.toml"]


def fastest_mode(path) -> dict:
    import numpy as np
    import scipy.sparse.linalg as sla

    from dpdjax.config import load_config
    from dpdjax.eigenmodes import stiffness
    from dpdjax.system import shell_model

    config = load_config(path)
    shell = shell_model(config)
    mesh = shell.mesh
    kwargs = {"axis": "tips"} if "tips" in mesh.groups else {}
    dense = mesh.n_vertices <= 700
    hessian = stiffness(mesh, shell.params, shell.model,
                        method="dense" if dense else "sparse", **kwargs)
    largest = (float(np.linalg.eigvalsh(hessian)[-1]) if dense else
               float(sla.eigsh(hessian, k=1, which="LA", return_eigenvectors=False)[0]))
    omega = math.sqrt(largest / shell.vertex_mass)
    return {"config": str(path), "vertices": mesh.n_vertices,
            "vertex_mass": shell.vertex_mass, "omega_max": omega,
            "period": 2 * math.pi / omega, "verlet_limit": 2.0 / omega,
            "first_resonance": math.pi / omega, "dt": config.run.dt,
            "omega_dt": omega * config.run.dt}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("configs", nargs="*", default=DEFAULT)
    p.add_argument("--out", default=str(ROOT / "out" / "shell_fastest_mode.json"))
    args = p.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    rows = []
    print("| config | vertices | vertex mass | omega_max (1/tau) | 2/omega_max | "
          "pi/omega_max | config dt | omega dt |")
    print("|---|---|---|---|---|---|---|---|")
    for path in args.configs:
        r = fastest_mode(ROOT / path if not pathlib.Path(path).is_absolute() else path)
        r["config"] = str(path)
        rows.append(r)
        print(f"| {path} | {r['vertices']} | {r['vertex_mass']:.4g} | {r['omega_max']:.4g} | "
              f"{r['verlet_limit']:.3g} | {r['first_resonance']:.3g} | {r['dt']:g} | "
              f"{r['omega_dt']:.2f} |", flush=True)
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
