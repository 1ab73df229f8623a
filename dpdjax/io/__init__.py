"""Output: HDF5 trajectories and checkpoints (h5py), XDMF for ParaView.

* `TrajectoryWriter` / `read_trajectory`: one HDF5 file per run (layout in
  `dpdjax.io.hdf5`), with an XDMF index beside it (`dpdjax.io.xdmf`).
* `write_checkpoint` / `read_checkpoint`: the full dynamic state and the neighbor list's
  reference positions, enough for a bit-identical restart in float64.
* `MemoryWriter`: the same writer interface, kept in memory (experiments, tests).
* `check_writable`: the never-overwrite-without-force rule, checked before a run starts.
"""

from dpdjax.io.hdf5 import (
    OutputError,
    TrajectoryWriter,
    check_writable,
    read_checkpoint,
    read_trajectory,
    summarize,
    write_checkpoint,
)
from dpdjax.io.memory import MemoryWriter
from dpdjax.io.xdmf import write_xdmf

__all__ = [
    "MemoryWriter",
    "OutputError",
    "TrajectoryWriter",
    "check_writable",
    "read_checkpoint",
    "read_trajectory",
    "summarize",
    "write_checkpoint",
    "write_xdmf",
]
