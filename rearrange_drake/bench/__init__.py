"""Benchmarks, run as `rearrange-drake bench NAME [--json PATH]`.

Each returns the shape of shared/DESIGN.md:
{"benchmark": NAME, "metrics": {...}, "targets": {metric: {"op", "value", "met"}}, "cases": [...]}
"""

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
