"""Benchmarks, run as `rearrange-drake bench NAME [--json PATH]`.

Each returns the shape of shared/DESIGN.md:
{"benchmark": NAME, "metrics": {...}, "targets": {metric: {"op", "value", "met"}}, "cases": [...]}
"""

import argparse
import importlib

# name -> module with `add_arguments(parser)`, `run(args) -> result` and optionally
# `report(result) -> str` (printed after the table).
BENCHMARKS = {
    "station": "rearrange_drake.bench.station",
    "perception": "rearrange_drake.bench.perception",
    "imagination": "rearrange_drake.bench.imagination",
    "lfd-tp-promp": "rearrange_drake.bench.lfd_tp_promp",
    "lfd-random": "rearrange_drake.bench.lfd_random",
    "e2e": "rearrange_drake.bench.e2e",
}


class BenchArgumentError(ValueError):
    """A benchmark option that cannot be used; the message names the option."""


def load(name: str):
    return importlib.import_module(BENCHMARKS[name])


def summary(name: str) -> str:
    """A benchmark's one-line description: the first line of its module's docstring, less
    its "bench NAME: " prefix."""
    first = (load(name).__doc__ or "").strip().splitlines()[0]
    text = first.split(": ", 1)[1] if first.startswith("bench ") and ": " in first else first
    return text.rstrip(".")


# ---------------------------------------------------------------- options (argparse types)

def _number(kind, text: str, minimum, inclusive: bool, what: str):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if value < minimum or (not inclusive and value == minimum):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
    return value


def positive_int(text: str) -> int:
    return _number(int, text, 1, True, "an integer of at least 1")


def count(text: str) -> int:
    return _number(int, text, 0, True, "an integer of at least 0")


def positive_float(text: str) -> float:
    return _number(float, text, 0.0, False, "a number above 0")


def nonnegative_float(text: str) -> float:
    return _number(float, text, 0.0, True, "a number of at least 0")


def share(text: str) -> float:
    value = _number(float, text, 0.0, True, "a number in [0, 1]")
    if value > 1.0:
        raise argparse.ArgumentTypeError(f"must be a number in [0, 1], got {text}")
    return value


# ---------------------------------------------------------------- progress

def steps(items, total: int, args, what: str = "runs"):
    """Yields items, showing on the command's progress (args.progress, if any: the CLI's
    progress.Progress) how many of `total` are done and the wall time left."""
    progress = getattr(args, "progress", None)
    label = f"bench {getattr(args, 'benchmark', '')}".strip()
    if progress is not None:
        progress.count(0, total, what, label)
    done = 0
    for item in items:
        yield item
        done += 1
        if progress is not None:
            progress.count(done, total, what, label)


def target(value: float, op: str, limit: float) -> dict:
    met = value >= limit if op == ">=" else value <= limit
    return {"op": op, "value": limit, "met": bool(met)}


def result(name: str, metrics: dict, targets: dict, cases: list) -> dict:
    return {"benchmark": name, "metrics": metrics, "targets": targets, "cases": cases}


def format_table(res: dict) -> str:
    rows = [("metric", "value", "target", "met")]
    for key, value in res["metrics"].items():
        t = res["targets"].get(key)
        rows.append((key, f"{value:.4g}" if isinstance(value, float) else str(value),
                     f"{t['op']} {t['value']:g}" if t else "", ("yes" if t["met"] else "NO")
                     if t else ""))
    widths = [max(len(r[i]) for r in rows) for i in range(4)]
    lines = [f"benchmark {res['benchmark']}"]
    for r in rows:
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    return "\n".join(lines)
