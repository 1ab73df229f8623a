"""EMB impermeability at the default DPD parameters (issue 5, item 3).

The Table S3 EMB (level-4 icosphere, 2,562 vertices) in a 25^3 box of DPD water (Table
S2), gas inside, 20,000 steps of the config (dt = 2e-3 with 20 substeps: 40 tau; the single step
at the Table S2 dt = 1e-4 is 2 tau); the leak count (gas beads
outside, water beads inside, by winding number) every ``--leak-every`` steps.
Before step 0 the fluid is relaxed around the fixed shell (``run.equilibrate_steps``,
`dpdjax.runner.Job.relax_fluid`); the leak count is also taken after it.
Writes ``out/emb_impermeability.json`` (leaks, temperature, volume and pressure series,
throughput, extrapolated time for the full run). A checkpoint
(``out/emb_impermeability.ckpt.h5``) and the partial JSON (``.partial.json``) are
written at every leak check, so ``--resume`` continues a run that was cut off.

Usage::

    python experiments/emb_impermeability.py              # the full 20,000 steps
    python experiments/emb_impermeability.py --resume     # continue a cut-off run
    python experiments/emb_impermeability.py --steps 500  # measure throughput, extrapolate

On 2 shared CPU cores the full run takes hours (see the JSON's ``extrapolated_s``); on
a GPU it is minutes.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import jax

jax.config.update("jax_enable_x64", True)

from dpdjax import io  # noqa: E402
from dpdjax.config import load_config  # noqa: E402
from dpdjax.runner import Job  # noqa: E402
from dpdjax.system import build_for_checkpoint, build_system  # noqa: E402

FULL_STEPS = 20_000


def _system_json(text: str) -> dict:
    """A config's JSON without the run length (a resumed run may be longer)."""
    data = json.loads(text)
    for key in ("steps", "checkpoint_every", "frame_every"):
        data["run"].pop(key, None)
    return data


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=FULL_STEPS)
    parser.add_argument("--config", default=str(pathlib.Path(__file__).parents[1]
                                                 / "configs" / "emb.toml"))
    parser.add_argument("--leak-every", type=int, default=1000)
    parser.add_argument("--dtype", default=None, choices=["float32", "float64"])
    parser.add_argument("--out", default="out/emb_impermeability.json")
    parser.add_argument("--resume", action="store_true",
                        help="continue from the checkpoint and partial JSON beside --out")
    args = parser.parse_args(argv)
    config = load_config(args.config)
    leak_every = min(args.leak_every, args.steps)
    run_values = {"steps": args.steps, "leak_every": leak_every,
                  "checkpoint_every": leak_every, "frame_every": args.steps}
    if args.dtype:
        run_values["dtype"] = args.dtype
    config = config.replace_run(**run_values)
    partial = pathlib.Path(args.out).with_suffix(".partial.json")
    ckpt_path = pathlib.Path(args.out).with_suffix(".ckpt.h5")
    partial.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    saved = io.read_checkpoint(ckpt_path) if args.resume else None
    system, x, v = (build_system(config) if saved is None else
                    build_for_checkpoint(config, saved))
    build_s = time.perf_counter() - t0
    job = Job(system)
    series = {"step": [], "temperature": [], "temperature_water": [], "temperature_gas": [],
              "temperature_shell": [], "volume": [], "pressure_water": []}
    if args.resume:
        if _system_json(saved["config_json"]) != _system_json(config.to_json()):
            raise SystemExit(f"resume: {ckpt_path} was written for another config")
        state = job.restore(saved)
        done = json.loads(partial.read_text())
        leaks, series, relax = done["leaks"], done["series"], done.get("relax")
        keep = [i for i, s_ in enumerate(series["step"]) if s_ <= int(state.step)]
        series = {k: [w[i] for i in keep] for k, w in series.items()}
        leaks = [r for r in leaks if r["step"] <= int(state.step)]
        print(f"resumed at step {int(state.step)} from {ckpt_path}", flush=True)
    else:
        t_relax = time.perf_counter()
        state = job.start(x, v)
        relax = dict(job.relax_stats, wall_s=time.perf_counter() - t_relax)
        leaks = [dict(step=0, **{k: w for k, w in job.leak_count(state).items()
                                 if k != "leaked"})]
        print(f"built {system.counts()} in {build_s:.1f} s; relaxation {relax}; "
              f"leaks at start: {leaks[0]}", flush=True)

    def measured():
        """Leak rows and chunk-end series so far, after those of a resumed run."""
        new = recorder.chunk_ends(series)
        return leaks + recorder.leaks, {k: w + new.get(k, []) for k, w in series.items()}

    def save_partial(step, row):
        print(f"step {step}: {row}", flush=True)
        # a cut-off run keeps what it measured so far
        done_leaks, done_series = measured()
        partial.write_text(json.dumps({"leaks": done_leaks, "series": done_series,
                                       "relax": relax}))

    recorder = io.MemoryWriter(on_leaks=save_partial, keep_frames=False)
    t1 = time.perf_counter()
    result = job.advance(state, args.steps - int(state.step), writer=recorder,
                         checkpoint=lambda s_: io.write_checkpoint(ckpt_path, job, s_),
                         progress=lambda p: print(
                             f"step {p['step']}  {p['steps_per_second']:.2f} steps/s  "
                             f"T = {p['temperature']:.3f}  V = {p['volume']:.3f}",
                             flush=True) if p["step"] % 500 == 0 else None)
    total_s = time.perf_counter() - t1
    leaks, series = measured()
    rate = result.steps_per_second
    out = {
        "gas_calibration": system.gas_calibration,
        "steps": args.steps, "dt": config.run.dt, "dtype": config.run.dtype,
        "beads": system.counts(), "n_beads": system.n_beads, "reason": result.reason,
        "message": result.message, "build_s": build_s, "run_s_with_compile": total_s,
        "steps_per_second": rate, "particle_steps_per_second": rate * system.n_beads,
        "extrapolated_s": FULL_STEPS / rate if rate == rate else None,
        "neighbor_rebuilds": job.driver.stats.rebuilds,
        "relaxation": relax, "resumed": args.resume,
        "leaks": leaks, "max_leaked": max(r["gas_outside"] + r["water_inside"] for r in leaks),
        "device": str(jax.devices()[0]),
        "series": series,
    }
    path = pathlib.Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(json.dumps({k: out[k] for k in ("steps", "steps_per_second",
                                          "particle_steps_per_second", "extrapolated_s",
                                          "max_leaked", "neighbor_rebuilds")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
