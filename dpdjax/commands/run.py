"""``dpdjax run CONFIG`` and ``dpdjax info FILE``.

``run`` validates the config (nothing is written on a bad one), refuses to overwrite an
existing output without ``--force``, builds the system (or restores a checkpoint with
``--restart``), runs with a progress line (steps/s, ETA, shell volume, temperature) and
writes ``OUT.h5`` (trajectory and observables), ``OUT.xdmf`` (ParaView), ``OUT.ckpt.h5``
(the restart file) and ``OUT.png`` (volume and pressure vs time). ``run.steps`` is the
run's total: a restart runs what is left of it, ``--steps N`` asks for N steps from the
start state. Ctrl-C stops at the next chunk boundary with a checkpoint. A blow-up stops
the run with a message naming the beads and the step; the last good checkpoint is kept.

Exit codes: 0 done, 2 bad input, 3 blow-up, 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import pathlib
import signal
import sys
import time

__all__ = ["add_run_parser", "add_info_parser", "run_command", "info_command",
           "output_paths", "plot_observables"]


def add_run_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("run", help="run a coupled shell-in-water simulation "
                                          "from a TOML config")
    p.add_argument("config", help="TOML config (see configs/)")
    p.add_argument("--steps", type=int, default=None,
                   help="run this many steps from the start state (fresh or --restart); "
                        "default: up to the config's total run.steps (a restart runs the "
                        "rest)")
    p.add_argument("--out", default=None, help="output HDF5 file (default: output.path); "
                   "checked before the system is built")
    p.add_argument("--restart", default=None, help="continue from this checkpoint")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--replicas", type=int, default=None, metavar="N",
                   help="an ensemble of N runs from the same start with noise seeds "
                        "system.seed + r, vmapped (and sharded over the devices when N is a "
                        "multiple of their number); replica r writes OUT_r<r>.h5 and its "
                        "own .xdmf, .ckpt.h5, .png")
    p.set_defaults(func=run_command)
    return p


def add_info_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("info", help="summarise a dpdjax output or checkpoint file")
    p.add_argument("file", help="a trajectory (.h5) or checkpoint (.ckpt.h5) written by "
                                "dpdjax run")
    p.set_defaults(func=info_command)
    return p


def output_paths(out, replica: int | None = None) -> dict:
    """The files a run (or replica ``replica`` of an ensemble) writes next to its HDF5
    output ``out``."""
    out = pathlib.Path(out)
    if replica is not None:
        out = out.with_name(f"{out.with_suffix('').name}_r{replica}{out.suffix or '.h5'}")
    stem = out.with_suffix("")
    return {"h5": out, "xdmf": stem.with_suffix(".xdmf"),
            "checkpoint": stem.with_name(stem.name + ".ckpt.h5"),
            "png": stem.with_suffix(".png")}


def _format_eta(seconds: float) -> str:
    if not seconds == seconds:  # NaN
        return "--:--"
    seconds = int(seconds)
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


def _progress_printer(quiet: bool):
    last = [0.0]
    tty = sys.stderr.isatty()

    def show(info):
        now = time.perf_counter()
        done = info["step"] >= info["end"]
        if quiet or (now - last[0] < 2.0 and not done):
            return
        last[0] = now
        rate = info["steps_per_second"]
        timing = (f"{rate:.1f} steps/s  ETA {_format_eta(info['eta'])}" if rate == rate
                  else "rate after the next chunk")        # the first includes compiling
        volume = f"V = {info['volume']:.4f}  " if info["volume"] == info["volume"] else ""
        line = (f"step {info['step']}/{info['end']}  {timing}  {volume}"
                f"T = {info['temperature']:.4f}  p = {info['pressure']:.3f}")
        print(("\r" + line) if tty else line, end="" if tty and not done else "\n",
              file=sys.stderr, flush=True)

    return show


def plot_observables(h5_path, png_path) -> pathlib.Path:
    """PNG of the shell volume and the pressures vs time; for an EMB under a pressure
    protocol the volume is drawn against S71 from the measured pressure difference
    (`dpdjax.plotting`)."""
    from dpdjax import plotting

    return plotting.plot_observables(h5_path, png_path)


def _log_stages(quiet: bool):
    """Print the build stages logged by `dpdjax.system` and `dpdjax.runner` on stderr,
    each with the seconds since the command started."""
    import logging

    logger = logging.getLogger("dpdjax")
    logger.handlers = [h for h in logger.handlers if not getattr(h, "_dpdjax_cli", False)]
    if quiet:
        return
    start = time.perf_counter()

    class Elapsed(logging.Formatter):
        def format(self, record):
            return f"[{time.perf_counter() - start:6.1f} s] {record.getMessage()}"

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(Elapsed())
    handler._dpdjax_cli = True
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    logger.propagate = False


def run_command(args) -> int:
    from dpdjax.config import load_config
    from dpdjax.io.hdf5 import check_writable

    config = load_config(args.config)
    if args.steps is not None:      # validated like run.steps (positive, whole chunks)
        try:
            config.replace_run(steps=args.steps)
        except ValueError as err:
            raise ValueError(f"--steps: {err}") from None
    out = pathlib.Path(args.out or config.output.path)
    replicas = args.replicas
    if replicas is not None and replicas < 1:
        raise ValueError(f"--replicas: {replicas}; allowed: >= 1")
    if replicas is not None and args.restart:
        raise ValueError("--replicas: an ensemble cannot be restarted yet; allowed: "
                         "--restart without --replicas (each replica's checkpoint restarts "
                         "as a single run)")
    ensemble = [output_paths(out, r) for r in range(replicas)] if replicas else None
    paths = output_paths(out) if ensemble is None else ensemble[0]
    checkpoint_data = None
    if args.restart:
        from dpdjax.io import read_checkpoint

        checkpoint_data = read_checkpoint(args.restart)
        if not config.same_system(checkpoint_data["config_json"]):
            raise ValueError(f"restart: {args.restart} was written for a different system; "
                             "allowed: the config it was written with (only [run] and "
                             "[output] may change, run.dtype excepted)")
    # A restart continues the trajectory at --out (cut back to the checkpoint's step) and
    # rewrites its XDMF, plot and checkpoint; anything else existing needs --force. A
    # parent that is a file or not writable is refused here too, before the build.
    continued = ("h5", "xdmf", "png", "checkpoint") if args.restart and not args.force else ()
    for each in ensemble or [paths]:
        for key in [k for k in each if k != "checkpoint"] + ["checkpoint"]:
            check_writable(each[key], force=args.force or key in continued)

    # the input is valid and the outputs writable: from here on, the build stages
    _log_stages(args.quiet)
    import logging

    logging.getLogger("dpdjax").info("%s: loading jax and building the system ...",
                                     args.config)
    import jax

    if config.run.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    from dpdjax import io
    from dpdjax.runner import Job
    from dpdjax.system import build_for_checkpoint, build_system

    system, positions, velocities = (build_system(config) if checkpoint_data is None else
                                     build_for_checkpoint(config, checkpoint_data))
    run = Job(system, replicas=replicas)
    state = (run.restore(checkpoint_data) if checkpoint_data is not None
             else run.start(positions, velocities))
    stop = {"flag": False}

    def on_sigint(signum, frame):
        if stop["flag"]:        # second Ctrl-C: give up at once
            raise KeyboardInterrupt
        stop["flag"] = True
        print("\ninterrupt: stopping after this chunk and writing a checkpoint "
              "(Ctrl-C again to abort)", file=sys.stderr)

    # run.steps is the run's total (a restart continues up to it, like LAMMPS's
    # "run N upto"); --steps N asks for N steps from the start state, fresh or restored
    start_step = int(run.replica(state, 0).step)      # every replica starts together
    if args.steps is not None:
        n_steps = args.steps
    else:
        n_steps = config.run.steps - start_step
        if n_steps <= 0:
            print(f"nothing to do: {args.restart} is at step {start_step}, run.steps = "
                  f"{config.run.steps} (pass --steps N for N more steps)")
            return 0
    each = ensemble or [paths]
    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        resume = None if checkpoint_data is None or args.force else start_step
        with contextlib.ExitStack() as stack:
            writers = [stack.enter_context(io.TrajectoryWriter(
                p["h5"], run, force=True, resume_step=resume)) for p in each]
            if checkpoint_data is None:
                for r, writer in enumerate(writers):
                    writer.write_frame(run, run.replica(state, r))

            def checkpoint(s):
                for r, p in enumerate(each):
                    io.write_checkpoint(p["checkpoint"], run, run.replica(s, r))

            result = run.advance(
                state, n_steps, writer=writers if replicas else writers[0],
                progress=_progress_printer(args.quiet), stop=lambda: stop["flag"],
                checkpoint=checkpoint)
    finally:
        signal.signal(signal.SIGINT, previous)
    for p in each:
        io.write_xdmf(p["h5"], p["xdmf"])
        if config.output.plot:
            plot_observables(p["h5"], p["png"])
    if result.reason == "blowup":
        kept = [str(p["checkpoint"]) for p in each if p["checkpoint"].exists()]
        print(f"error: {result.message}; last good checkpoint: "
              f"{', '.join(kept) if kept else 'none written yet'}", file=sys.stderr)
        return 3
    rate = result.steps_per_second
    runs = replicas or 1
    wrote = (f"{paths['h5']}, {paths['xdmf']}, {paths['checkpoint']}"
             + (f", {paths['png']}" if config.output.plot else ""))
    if replicas:
        wrote = f"{replicas} replicas: {wrote} ... ({each[-1]['h5'].name})"
    print(f"{result.reason}: step {int(run.replica(result.state, 0).step)}, {rate:.1f} "
          f"steps/s ({rate * runs * system.n_beads:.3g} particle-steps/s"
          f"{f' over {runs} replicas' if replicas else ''}, compilation excluded); "
          f"wrote {wrote}")
    return 130 if result.reason == "interrupted" else 0


def info_command(args) -> int:
    from dpdjax.io.hdf5 import OutputError, summarize

    path = pathlib.Path(args.file)
    if not path.exists():
        raise OutputError(f"info: {path} does not exist; allowed: a file written by "
                          "dpdjax run")
    print(summarize(path))
    return 0
