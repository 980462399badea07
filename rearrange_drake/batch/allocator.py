"""The memory allocator a batch's workers run with.

A run's plant steps allocate and free many small buffers (SAP's and the contact queries'
Eigen vectors): glibc's malloc and free are about a tenth of perf's samples of a run.
jemalloc serves them faster. Each engine starts its workers with it preloaded (LD_PRELOAD
in the environment a worker process starts with; the batch's own process keeps glibc's). A
run's figures are the same bit for bit: the allocator decides where a buffer lies, not what
is computed in it (test_allocator: test_the_allocator_changes_no_figure_of_a_run).

Which one: $REARRANGE_DRAKE_ALLOCATOR where set (a malloc library's path, e.g. mimalloc's, or
`system` for the C library's own); else jemalloc where the system has it (Debian:
`apt-get install libjemalloc2`; .ci/run installs it), else the system's. A process started
with LD_PRELOAD already set keeps it: its workers inherit it as it is.
"""

import dataclasses as dc
import os
import sys
import sysconfig
from pathlib import Path

from rearrange_drake.batch.runs import BatchError

ENV = "REARRANGE_DRAKE_ALLOCATOR"
SYSTEM = "system"
JEMALLOC = "libjemalloc.so.2"


@dc.dataclass(frozen=True)
class Allocator:
    name: str  # what the batch's summary records (batch.allocator)
    preload: str | None = None  # the library's path, set as a worker's LD_PRELOAD; None: none

    def env(self) -> dict:
        """What a worker's environment gets on top of this process's."""
        return {"LD_PRELOAD": self.preload} if self.preload else {}


# What a Ray cluster's workers run with: whatever environment the cluster gives them (a
# library path here may not exist on its nodes).
CLUSTERS_OWN = Allocator("the cluster's own")


def worker_allocator() -> Allocator:
    """The allocator workers start with (module docstring); BatchError for a
    $REARRANGE_DRAKE_ALLOCATOR that names no file."""
    inherited = os.environ.get("LD_PRELOAD", "").strip()
    if inherited:
        return Allocator(f"LD_PRELOAD={inherited} (inherited)")
    chosen = os.environ.get(ENV, "").strip()
    if chosen == SYSTEM:
        return Allocator(SYSTEM)
    if chosen:
        path = Path(chosen)
        if not path.is_file():
            raise BatchError(f"{ENV}={chosen}: no such library file (the path of a malloc "
                             f"library, e.g. libjemalloc.so.2, or '{SYSTEM}')")
        return Allocator(path.name, str(path.resolve()))
    if not sys.platform.startswith("linux"):
        return Allocator(SYSTEM)
    found = _system_library(JEMALLOC)
    return Allocator("jemalloc", str(found)) if found is not None else Allocator(SYSTEM)


def _system_library(filename: str) -> Path | None:
    """The library file in the system's library folders, or None. Looked up by name, never
    loaded: loaded into this process it would serve some of its allocations and not others."""
    multiarch = sysconfig.get_config_var("MULTIARCH") or ""
    folders = [f"/usr/lib/{multiarch}", f"/lib/{multiarch}", "/usr/lib64", "/usr/lib",
               "/usr/local/lib"]
    return next((Path(f) / filename for f in folders if (Path(f) / filename).is_file()), None)

