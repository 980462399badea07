"""results.jsonl: one JSON object per line, appended by the batch's own process (the only
writer, under a lock on the folder) as each run finishes.

Each line is written whole by one write() of an O_APPEND file and fsync'ed, so a batch killed
at any moment leaves every earlier line intact and at most its last line cut short; reading
drops such a tail (and resume cuts it off before appending: test_batch:
test_a_truncated_last_line_is_dropped_and_cut_off).
"""

import fcntl
import json
import os
from pathlib import Path

from rearrange_drake.batch.runs import BatchError

RESULTS = "results.jsonl"
SUMMARY = "summary.json"
LOCK = ".batch.lock"


def read_records(path: Path) -> tuple[list[dict], int]:
    """The records of a results file, and the byte length of its whole lines (a cut-short
    last line, without its newline, is left out). A line in the middle that does not parse
    is a BatchError naming the file and line: the file was written by something else."""
    if not path.exists():
        return [], 0
    data = path.read_bytes()
    records, good = [], 0
    lines = data.split(b"\n")
    for k, line in enumerate(lines):
        last = k == len(lines) - 1  # after the final newline: "" or a cut-short line
        if last:
            break
        if line.strip():
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                raise BatchError(f"{path}: line {k + 1} is not JSON; not a batch's "
                                 f"results file") from None
            if not isinstance(record, dict) or "key" not in record:
                raise BatchError(f"{path}: line {k + 1} is not a run's record")
            records.append(record)
        good += len(line) + 1
    return records, good


class ResultsFile:
    """The batch folder's results.jsonl, open for appending while the batch runs; the folder
    locked so that a second batch on it stops at once instead of interleaving lines."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.path = self.folder / RESULTS
        self._lock = None
        self._fd = None

    def open(self) -> list[dict]:
        """Locks the folder, cuts a cut-short last line off, opens for appending; returns the
        records already there."""
        self.folder.mkdir(parents=True, exist_ok=True)
        self._lock = open(self.folder / LOCK, "w")
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock.close()
            self._lock = None
            raise BatchError(f"--out {self.folder}: another batch is writing there") from None
        records, good = read_records(self.path)
        if self.path.exists() and self.path.stat().st_size != good:
            os.truncate(self.path, good)  # a line cut short by a kill: its run runs again
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        return records

    def append(self, record: dict) -> None:
        line = (json.dumps(record, allow_nan=True) + "\n").encode()
        written = os.write(self._fd, line)
        while written < len(line):  # a regular file takes it whole; this is a guard
            written += os.write(self._fd, line[written:])
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self._lock is not None:
            self._lock.close()
            self._lock = None


def write_json(path: Path, data: dict) -> None:
    """Writes a JSON file whole or not at all (a temporary file beside it, then renamed)."""
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)
