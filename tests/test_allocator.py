"""The allocator batch workers are started with (rearrange_drake.batch.allocator)."""

import os
import subprocess
from pathlib import Path

import pytest

from rearrange_drake.batch import allocator
from rearrange_drake.batch.allocator import ENV, SYSTEM, worker_allocator
from rearrange_drake.batch.engines import LocalEngine, RayEngine
from rearrange_drake.batch.runner import run_batch
from rearrange_drake.batch.runs import BatchError, build_runs
from rearrange_drake.batch.summary import report

from test_batch import same_figures, tiny_tables


@pytest.fixture
def clean_env(monkeypatch):
    monkeypatch.delenv("LD_PRELOAD", raising=False)
    monkeypatch.delenv(ENV, raising=False)
    return monkeypatch


def found_allocator(clean_env):
    """The allocator this machine's workers get by default; skips where it has none (the
    figures' test needs a real one: .ci/run installs jemalloc)."""
    chosen = worker_allocator()
    if chosen.preload is None:
        pytest.skip("no jemalloc here (apt-get install libjemalloc2)")
    return chosen


def marker_library(folder: Path) -> Path:
    """A shared library of one variable, built with gcc: preloaded, it shows in a process's
    /proc/PID/maps and changes nothing else, so the preload mechanism is tested on any
    machine, with or without an allocator to preload."""
    source = folder / "marker.c"
    source.write_text("int rearrange_drake_preload_marker = 1;\n")
    library = folder / "librdmarker.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-o", str(library), str(source)], check=True)
    return library


def mapped(pid: int, library: Path) -> bool:
    return str(library.resolve()) in Path(f"/proc/{pid}/maps").read_text()


def test_the_allocator_is_the_one_asked_for_else_one_found(clean_env, tmp_path):
    clean_env.setenv(ENV, SYSTEM)
    assert worker_allocator().preload is None and worker_allocator().env() == {}
    library = tmp_path / "libmine.so"
    library.write_bytes(b"")
    clean_env.setenv(ENV, str(library))
    assert worker_allocator().env() == {"LD_PRELOAD": str(library.resolve())}
    clean_env.setenv(ENV, str(tmp_path / "missing.so"))
    with pytest.raises(BatchError, match=f"{ENV}=.*missing.so: no such library file"):
        worker_allocator()
    with pytest.raises(BatchError):
        LocalEngine(1)  # the engine asks before it starts anything
    # A process started with LD_PRELOAD set keeps it: its workers inherit it as it is.
    clean_env.setenv("LD_PRELOAD", "libother.so")
    assert worker_allocator().preload is None and "libother.so" in worker_allocator().name
    clean_env.delenv("LD_PRELOAD")
    clean_env.delenv(ENV)
    # Where none is asked for: jemalloc from the system's folders, else the system's own.
    clean_env.setattr(allocator, "_system_library", lambda name: Path("/opt") / name)
    assert worker_allocator().env() == {"LD_PRELOAD": "/opt/libjemalloc.so.2"}
    clean_env.setattr(allocator, "_system_library", lambda name: None)
    assert worker_allocator().name == SYSTEM


def test_a_local_worker_runs_with_the_allocator_and_the_batch_without(clean_env, tmp_path):
    library = marker_library(tmp_path)
    clean_env.setenv(ENV, str(library))
    engine = LocalEngine(1)
    try:
        engine.start(1)
        worker = engine._workers[0]
        assert worker.ready and mapped(worker.process.pid, library)
        assert not mapped(os.getpid(), library)
    finally:
        engine.shutdown()


@pytest.mark.slow
def test_the_local_ray_a_batch_starts_gives_its_workers_the_allocator(clean_env, tmp_path):
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()  # (its own instance: one already running keeps its env)
    library = marker_library(tmp_path)
    clean_env.setenv(ENV, str(library))
    engine = RayEngine(1)
    try:
        engine.start(1)
        assert engine.allocator.preload == str(library.resolve()) and engine.warmed
        assert all(mapped(int(worker.split(":")[1]), library) for worker in engine.warmed)
        assert not mapped(os.getpid(), library)
    finally:
        engine.shutdown()
    assert RayEngine(1, "127.0.0.1:1").allocator.name == "the cluster's own"


@pytest.mark.slow
def test_the_allocator_changes_no_figure_of_a_run(clean_env, tmp_path):
    """The same run with the system's malloc and with the allocator found: every figure but
    the wall-clock ones is the same, and the summary says which one each batch had."""
    chosen = found_allocator(clean_env)
    runs = build_runs(tables=tiny_tables([0], duration=4.0))
    clean_env.setenv(ENV, SYSTEM)
    system = run_batch(runs, tmp_path / "system", LocalEngine(1), run_timeout=240)
    clean_env.delenv(ENV)
    preloaded = run_batch(runs, tmp_path / "preloaded", LocalEngine(1), run_timeout=240)
    assert system.info()["allocator"] == SYSTEM
    assert preloaded.info()["allocator"] == chosen.name
    assert f"workers' allocator: {chosen.name}" in report({"cases": [],
                                                           "batch": preloaded.info()})
    assert len(system.records) == len(preloaded.records) == 1
    assert same_figures(system.records[0], preloaded.records[0]) == {}
