"""A fault drill: a small batch interrupted and resumed with one of its workers killed, so
that a benchmark measures, rather than assumes, that a killed batch or worker loses no run
(bench e2e's runs_lost).

1. `rearrange-drake batch` runs DRILL_RUNS tiny runs in a process group of its own, which is
   killed (SIGKILL, the whole group) as soon as its first result is in results.jsonl;
2. the batch is resumed in this process with --resume, and while it runs the worker of the
   first run seen in its running/ folder is killed (SIGKILL) after KILL_AFTER_S.

Where the workers are not on this machine (a Ray cluster elsewhere) no marker appears and
no worker is killed: `workers_killed` says so.
"""

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from rearrange_drake.batch.results import RESULTS, read_records
from rearrange_drake.batch.runner import RUNNING

DRILL_RUNS = 3
DRILL_DURATION = 3.0  # simulated s of each run (one object on a UR3 table)
KILL_AFTER_S = 1.0  # wall s a run has been running when its worker is killed
WAIT_S = 300.0  # the longest the drill waits for the first result or a run to kill


def drill_arguments(engine: str, address, out: Path) -> list[str]:
    args = ["--random-tables", "ur3", "--seeds", f"0-{DRILL_RUNS - 1}", "--objects", "1-1",
            "--set", f"simulation.max_duration={DRILL_DURATION}", "--noise", "none",
            "--jobs", "2", "--engine", engine, "--out", str(out), "--quiet"]
    return args + (["--address", address] if address else [])


def kill_a_worker(folder: Path, killed: list, after_s: float = KILL_AFTER_S,
                  timeout: float = WAIT_S) -> threading.Thread:
    """A thread that SIGKILLs the worker of the first run marked in folder/running/ once it
    has run after_s, and appends (marker name, pid) to killed; gives up after timeout."""
    started = time.time()  # a marker older than the thread is a killed batch's: left alone
    def watch():
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            markers = sorted((folder / RUNNING).glob("*.pid")) if (folder / RUNNING).is_dir() \
                else []
            for marker in markers:
                try:
                    if marker.stat().st_mtime < started:
                        continue
                    pid = int(marker.read_text())
                except (OSError, ValueError):
                    continue  # being written, or gone
                time.sleep(after_s)
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    continue  # it finished first: the next one
                killed.append((marker.stem, pid))
                return
            time.sleep(0.05)
    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def fault_drill(engine: str, address=None, progress=None) -> dict:
    """Runs the drill on `engine`: {"runs", "lost", "interrupted_after", "workers_killed",
    "resumed", ...}."""
    from rearrange_drake.batch import command
    from rearrange_drake.batch.engines import make_engine
    from rearrange_drake.batch.runner import run_batch
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "drill"
        argv = drill_arguments(engine, address, out)
        proc = subprocess.Popen([sys.executable, "-m", "rearrange_drake", "batch", *argv],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        try:
            deadline = time.monotonic() + WAIT_S
            while time.monotonic() < deadline and proc.poll() is None and not any(
                    r.get("status") == "ok" for r in read_records(out / RESULTS)[0]):
                time.sleep(0.1)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(30)
        first = sum(r.get("status") == "ok" for r in read_records(out / RESULTS)[0])
        parser = argparse.ArgumentParser()
        command.add_arguments(parser)
        args = parser.parse_args(argv)
        runs = command.runs_of(args)  # the same runs, as the command built them
        killed: list = []
        watcher = kill_a_worker(out, killed)
        outcome = run_batch(runs, out, make_engine(engine, 2, address), resume=True,
                            run_timeout=WAIT_S, progress=progress, label="bench e2e: drill")
        watcher.join(1.0)
    return {"engine": engine, "address": address, "runs": len(runs), "lost": outcome.lost,
            "finished_before_the_kill": first, "skipped_on_resume": outcome.skipped,
            "workers_killed": len(killed), "wall_s": round(outcome.wall_s, 2)}
