"""StageTimer: wall-clock seconds a run spends per stage (perception, imagination, planning,
trajectory generation), summed over the run, for the report. A diagnostic: the systems add
to it while they work, nothing in the simulation reads it."""

import time
from collections import defaultdict
from contextlib import contextmanager


class StageTimer:
    def __init__(self):
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)

    @contextmanager
    def stage(self, name: str):
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] += time.perf_counter() - start
            self.calls[name] += 1

    def record(self) -> dict:
        return {name: {"s": round(self.seconds[name], 4), "calls": self.calls[name]}
                for name in sorted(self.seconds)}

