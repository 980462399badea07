"""Progress on stderr: a bar with an estimate of the wall time left on a terminal, one line
per phase otherwise (a log file, a pipe, a CI job), nothing when disabled (`--quiet`).

`Progress.stage` names a stage; `Progress.sim` shows simulated time against the run's
expected end and cap (`run`); `Progress.count` shows how many of a benchmark's runs are done
(`bench`). The caller says what is expected; this module only draws and times.
"""

import sys
import time

BAR_WIDTH = 24  # characters of the bar
LOG_EVERY = 10.0  # simulated seconds between lines in a log when the phase does not change
MIN_SAMPLE_S = 0.5  # wall seconds measured before a rate is trusted for an estimate


def clock_text(seconds: float) -> str:
    """Seconds as m:ss (h:mm:ss from an hour)."""
    s = max(0, int(round(seconds)))
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def bar(share: float, width: int = BAR_WIDTH) -> str:
    share = min(1.0, max(0.0, share))
    full = int(round(share * width))
    return "|" + "#" * full + "-" * (width - full) + "|"


class Progress:
    """stream: where to write (default stderr); enabled: False writes nothing; tty: draw a bar
    rewritten in place (default: whether the stream is a terminal); clock: wall seconds."""

    def __init__(self, stream=None, enabled: bool = True, tty: bool | None = None,
                 clock=time.perf_counter):
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = getattr(self.stream, "isatty", lambda: False)() if tty is None else tty
        self._clock = clock
        self._line = ""  # what the bar shows now (tty), to be cleared by the next line
        self._phase, self._logged_t = None, -1e9
        self._start = None  # (wall, simulated or done count) when the measured part began

    # ------------------------------------------------------------ stages

    def stage(self, text: str) -> None:
        self.done()  # a bar showing stays, the stage goes on the next line
        self._start = None
        self._emit(f"[{text}]", final=True)

    def done(self, text: str = "") -> None:
        """Ends a bar (tty): what it shows stays, with `text` after it."""
        if self.enabled and self.tty and self._line:
            self._emit(self._line + (f"  {text}" if text else ""), final=True)

    # ------------------------------------------------------------ run

    def sim(self, t: float, cap: float, phase: str, detail: str = "",
            expected_end: float | None = None, final: bool = False) -> None:
        """Simulated time t of at most cap seconds; phase (e.g. "move, round 1") and detail
        (e.g. "3 move(s)"); expected_end: when the run is expected to end (simulated s),
        for the bar and the estimate of wall time left; final: the last update (a log gets
        its line)."""
        now = self._clock()
        if self._start is None:
            self._start = (now, t)
        end = min(cap, max(t, expected_end if expected_end is not None else cap))
        status = phase + (f", {detail}" if detail else "")
        if self.tty:
            left = self._left(now, t, end)
            self._emit(f"[simulate] {bar(t / end if end > 0 else 1.0)} {t:6.1f} s of "
                       f"~{end:.0f} s (cap {cap:g} s)  {status}"
                       + (f"  ~{clock_text(left)} left" if left is not None and not final
                          else ""), final=final)
            return
        if not final and phase == self._phase and t - self._logged_t < LOG_EVERY:
            return  # a log gets a line per phase, and one every LOG_EVERY simulated s
        self._phase, self._logged_t = phase, t
        self._emit(f"[simulate] t = {t:6.2f} s (cap {cap:g} s)  {status}", final=True)

    # ------------------------------------------------------------ bench

    def count(self, done: int, total: int, what: str = "runs", label: str = "bench") -> None:
        """done of total units of work (runs, tables, splits) finished."""
        now = self._clock()
        if self._start is None or done == 0:  # a new count starts its own clock
            self._start = (now, done)
        left = self._left(now, done, total)
        text = (f"[{label}] {bar(done / total if total else 1.0)} {done}/{total} {what}"
                if self.tty else f"[{label}] {done}/{total} {what} done")
        text += f" in {clock_text(now - self._start[0])}"
        if left is not None and done < total:
            text += f", ~{clock_text(left)} left"
        self._emit(text, final=not self.tty or done >= total)

    # ------------------------------------------------------------ drawing

    def _left(self, now: float, x: float, end: float) -> float | None:
        """Wall seconds left to reach `end` at the rate measured since the start."""
        wall0, x0 = self._start
        if now - wall0 < MIN_SAMPLE_S or x <= x0:
            return None
        return (end - x) * (now - wall0) / (x - x0)

    def _emit(self, line: str, final: bool) -> None:
        if not self.enabled:
            return
        if self.tty:  # one line rewritten in place; a final one stays
            self.stream.write("\r" + line.ljust(len(self._line)) + ("\n" if final else ""))
            self._line = "" if final else line
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
