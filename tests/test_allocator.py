"""The allocator batch workers are started with (rearrange_drake.batch.allocator)."""

from pathlib import Path

import pytest

from rearrange_drake.batch import allocator
from rearrange_drake.batch.allocator import ENV, SYSTEM, worker_allocator
from rearrange_drake.batch.engines import LocalEngine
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
    """The allocator this machine's workers get by default; skips where it has none."""
    chosen = worker_allocator()
    if chosen.preload is None:
        pytest.skip("no jemalloc here (apt-get install libjemalloc2)")
    return chosen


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

def test_a_local_worker_runs_with_the_allocator_and_the_batch_without(clean_env):
    chosen = found_allocator(clean_env)
    engine = LocalEngine(1)
    try:
        engine.start(1)
        worker = engine._workers[0]
        assert worker.ready
        maps = Path(f"/proc/{worker.process.pid}/maps").read_text()
        assert Path(chosen.preload).name in maps
        assert Path(chosen.preload).name not in Path("/proc/self/maps").read_text()
    finally:
        engine.shutdown()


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
