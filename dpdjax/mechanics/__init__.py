"""Quasi-static mechanics of membranes: equilibria under load, buckling, volume control.

The public API is :mod:`dpdjax.quasistatic`; the modules here, each about one idea, are
layered (a module imports only those above it)::

    linalg        sparse Hessians by colouring, low-rank updates, eigenpairs, inertia
    loads         Load and the S3 loads (tweezers, GV pull and torsion, sheet edges);
                  the rigid-body pins of a free shell
    problem       Problem: the potential Pi on the free DOFs, compiled
    solve         solve: Newton / scipy minimisation, tolerances, Equilibrium,
                  NotConvergedError and the on_failure policy
    continuation  load stepping, buckling (bisection of the critical load), the
                  post-buckled state
    volume        solve_volume: prescribed volume by augmented Lagrangian; the
                  bordered (branch-following) Newton corrector
    volume_path   volume_continuation through snap-through
    measure       strains of a sheet and of a cylinder, line fits, the mirror-buckled
                  start (NumPy only)
    shells        the shell theory the S3 measurements compare with (S65, S71, S73,
                  S28-S31, S78) and the Table S3 parameter sets; no solver
    sheet, emb, gv  the S3.1-S3.3 measurements (Figs S3-S7) that experiments/ plot

:mod:`dpdjax.eigenmodes` uses :mod:`.linalg` alone. Importing this package imports
nothing else: ``dpdjax.mechanics.linalg`` comes without the solver.
"""
