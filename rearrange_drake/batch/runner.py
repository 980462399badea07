"""run_batch: many runs on an engine, each result appended to results.jsonl as it arrives.

The batch's own process is the only one that writes: a run's record is appended when its
worker reports back, so a batch killed at any point keeps every run that finished, and
`resume` skips those (by key; a run whose scenario data changed since is an error, not a
silent mix). A run that raises is recorded with its error and run again up to `retries`
times; a run whose worker was lost (killed, out of memory) is recorded as lost and run
again (the local engine requeues it up to LOST_WORKER_RETRIES times, Ray retries it itself);
a run past `run_timeout` wall seconds is stopped and counts as an error.

Record fields: key, digest, case, setup, seed, grid ({key: value}), status (ok | error |
lost), attempt (its number, from 1), worker (host:pid), then an ok run's figures
(task.figures) or an error's `error` and `traceback`.
"""

import collections
import dataclasses as dc
import time
from pathlib import Path

from rearrange_drake.batch.engines import LOST_WORKER_RETRIES, Done
from rearrange_drake.batch.results import RESULTS, ResultsFile, read_records
from rearrange_drake.batch.runs import BatchError, slug

POLL_S = 0.5  # the longest the batch waits on its engine before it looks at the clock
RUNNING = "running"  # subfolder: a <run>.pid file per run in progress (task.execute)


@dc.dataclass
class BatchOutcome:
    """What a batch left in results.jsonl, read back from it: records (the ok record of each
    run asked for that has one, in the order asked), failed (the last error of each run that
    has none), lost (runs asked for without an ok record: failed ones and any never
    recorded), skipped (finished before, skipped on resume), the wall seconds from the first
    run submitted to the last result, and how it ran."""
    records: list
    failed: list
    asked: int
    lost: int
    skipped: int
    wall_s: float
    engine: str
    jobs: int
    address: str | None
    attempts: dict  # key -> (errors, lost workers) of this invocation
    allocator: str = "system"  # what the workers ran with (batch.allocator)

    def info(self) -> dict:
        return {"engine": self.engine, "jobs": self.jobs, "address": self.address,
                "allocator": self.allocator,
                "runs_asked": self.asked, "runs_ok": len(self.records),
                "runs_failed": len(self.failed), "runs_skipped_on_resume": self.skipped,
                "wall_s": round(self.wall_s, 2)}


def _record(spec, status: str, attempt: int, data: dict) -> dict:
    return {"key": spec.key, "digest": spec.digest, "case": spec.case, "setup": spec.setup,
            "seed": spec.seed, "grid": dict(spec.grid), "status": status, "attempt": attempt,
            **{k: v for k, v in data.items() if k not in ("case", "setup", "status")}}


def check_out(out: Path, runs, resume: bool) -> list[dict]:
    """Before anything runs or is written: the folder can be written, holds no earlier
    batch's results unless resuming, and a resumed batch's finished runs are these runs'.
    Returns the records already there."""
    from rearrange_drake.run import OutputError, check_out_dir
    try:
        check_out_dir(out)
    except OutputError as e:
        raise BatchError(f"--out {e}") from None
    path = out / RESULTS
    if path.exists() and not resume:
        raise BatchError(f"--out {out}: holds an earlier batch's {RESULTS}; --resume to go on "
                         f"with it, or another folder")
    records, _ = read_records(path)
    digests = {r.key: r.digest for r in runs}
    for rec in records:
        if rec.get("status") == "ok" and rec["key"] in digests \
                and rec.get("digest") != digests[rec["key"]]:
            raise BatchError(f"--resume: run {rec['key']!r} in {path} was made with other "
                             f"settings (its scenario data differ); use another --out")
    return records


def run_batch(runs, out, engine, retries: int = 1, run_timeout: float = 0.0,
              resume: bool = False, progress=None, label: str = "batch") -> BatchOutcome:
    """Runs `runs` (RunSpecs) on `engine` (engines.make_engine), appending to
    out/results.jsonl; BatchError before anything runs where the folder or a resume does
    not fit. progress: a progress.Progress for runs done of the batch."""
    out = Path(out)
    earlier = check_out(out, runs, resume)
    by_key = {r.key: r for r in runs}
    finished = {rec["key"] for rec in earlier if rec.get("status") == "ok" and rec["key"] in by_key}
    queue = collections.deque(r for r in runs if r.key not in finished)
    errors, lost = collections.Counter(), collections.Counter()
    if queue:
        # Before anything is written (a missing Ray, a bad address); the workers ready. An
        # interrupted or failed start leaves no worker or local Ray behind.
        try:
            engine.start(len(queue))
        except BaseException:
            engine.shutdown()
            raise
    results = ResultsFile(out)
    try:
        results.open()
    except BatchError:
        engine.shutdown()
        raise
    running = out / RUNNING
    running.mkdir(exist_ok=True)
    for stale in running.glob("*.pid"):  # a killed batch's: none of them runs now (the lock)
        stale.unlink(missing_ok=True)
    total, done = len(runs), len(finished)
    if progress is not None:
        progress.count(done, total, "runs", label)
    inflight = {}  # task id -> (spec, monotonic start)
    next_id = 0
    start = time.perf_counter()
    try:
        while queue or inflight:
            while queue and len(inflight) < engine.jobs:
                spec = queue.popleft()
                engine.submit(next_id, spec.to_dict(), str(running))
                inflight[next_id] = (spec, time.monotonic())
                next_id += 1
            events = engine.poll(POLL_S)
            now = time.monotonic()
            for task_id, (spec, started) in list(inflight.items()):
                if run_timeout and now - started > run_timeout and \
                        all(e.task_id != task_id for e in events):
                    engine.cancel(task_id)
                    events.append(Done(task_id, {
                        "status": "error", "error": f"stopped after --run-timeout "
                        f"{run_timeout:g} s of wall time", "traceback": ""}))
            for event in events:
                spec, _ = inflight.pop(event.task_id)
                (running / f"{slug(spec.key)}.pid").unlink(missing_ok=True)
                attempt = errors[spec.key] + lost[spec.key] + 1
                if isinstance(event, Done) and event.record.get("status") == "ok":
                    results.append(_record(spec, "ok", attempt, event.record))
                    done += 1
                    if progress is not None:
                        progress.count(done, total, "runs", label)
                    continue
                if isinstance(event, Done):
                    errors[spec.key] += 1
                    again = errors[spec.key] <= retries
                    results.append(_record(spec, "error", attempt, event.record))
                    what = f"raised {event.record.get('error')}"
                else:
                    lost[spec.key] += 1
                    again = not event.final and lost[spec.key] <= LOST_WORKER_RETRIES
                    results.append(_record(spec, "lost", attempt, {"error": event.why}))
                    what = f"lost its worker ({event.why})"
                _say(progress, f"[{label}] {spec.key}: attempt {attempt} {what}"
                     + ("; running it again" if again else "; giving up on it"))
                if again:
                    queue.append(spec)
    finally:
        wall = time.perf_counter() - start
        engine.shutdown()
        results.close()
        if running.exists() and not any(running.iterdir()):
            running.rmdir()
    return outcome(out, runs, len(finished), wall, engine, errors, lost)


def outcome(out: Path, runs, skipped: int, wall: float, engine, errors, lost) -> BatchOutcome:
    """The batch as results.jsonl holds it (read back: what is there is what counts)."""
    records, _ = read_records(Path(out) / RESULTS)
    ok, failed = {}, {}
    for rec in records:
        if rec.get("status") == "ok":
            ok[rec["key"]] = rec
        else:
            failed[rec["key"]] = rec
    keys = [r.key for r in runs]
    mine = [ok[k] for k in keys if k in ok]
    return BatchOutcome(records=mine, failed=[failed[k] for k in keys
                                              if k not in ok and k in failed],
                        asked=len(keys), lost=len(keys) - len(mine), skipped=skipped,
                        wall_s=wall, engine=engine.name, jobs=engine.jobs,
                        address=engine.address,
                        attempts={k: (errors[k], lost[k]) for k in set(errors) | set(lost)},
                        allocator=engine.allocator.name)


def _say(progress, line: str) -> None:
    """A line between the progress bar's updates (nothing with --quiet)."""
    if progress is None or not progress.enabled:
        return
    progress.done()
    progress.stream.write(line + "\n")
    progress.stream.flush()
