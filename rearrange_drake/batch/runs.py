"""What a batch runs: one `RunSpec` per run, carrying its scenario as raw data (Drake objects
do not pickle; the worker rebuilds the diagram), named by a stable key for resume.

Runs come from scenario files (paths, folders or globs), from seeded random tables (arm
setups x seeds, the object count drawn per seed) and from `--grid` items (the product of
their values over every run).
"""

import dataclasses as dc
import glob as globbing
import hashlib
import itertools
import json
import re
from pathlib import Path

SETUPS = {  # the arm mounts of the shipped scenarios
    "ur3": [{"kind": "ur3", "base_xyz": [0.0, -0.42, 0.75], "base_yaw_deg": 90}],
    "tiago": [{"kind": "tiago", "base_xyz": [0.0, 0.62, 0.0], "base_yaw_deg": -90}],
}
SETUPS["both"] = SETUPS["ur3"] + SETUPS["tiago"]
# Random tables hold 3-6 objects, 3 + seed % 4: the count bench e2e has always drawn, so its
# tables (and figures) stay those of earlier versions (test_end_to_end:
# test_random_tables_are_valid_scenarios_of_three_to_six_objects).
DEFAULT_OBJECTS = (3, 6)
# --randomize: the world the robot's nominal models must cope with (scenario key `world`).
RANDOM_WORLD = {"friction": [0.5, 1.0], "mass_scale": 0.2, "com_offset": 0.005,
                "size_scale": 0.03, "table_height": 0.01}
FILE_SETUP = "scenario"  # the setup of a run from a scenario file


class BatchError(ValueError):
    """A batch that cannot be run as asked; the message names the option or file."""


@dc.dataclass(frozen=True)
class RunSpec:
    """One run: its scenario as raw data (every override applied) and where it came from.

    key: case | setup | seed | grid items, the run's identity in results.jsonl (resume);
    digest: a hash of the scenario data, so a resumed batch notices a run whose settings
    changed; keep: a folder for its outputs ("" for none)."""
    case: str
    setup: str
    seed: int
    grid: tuple  # ((key, value text), ...) in --grid order
    raw: dict
    source: str
    keep: str = ""

    @property
    def key(self) -> str:
        return "|".join([self.case, self.setup, str(self.seed),
                         *(f"{k}={v}" for k, v in self.grid)])

    @property
    def digest(self) -> str:
        text = json.dumps(self.raw, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def to_dict(self) -> dict:
        """Plain data for a worker on any engine (json- and pickle-safe)."""
        return {"case": self.case, "setup": self.setup, "seed": self.seed,
                "grid": [list(item) for item in self.grid], "raw": self.raw,
                "source": self.source, "keep": self.keep, "key": self.key,
                "digest": self.digest}


def slug(text: str) -> str:
    """A file name for a run's outputs: letters, digits and ._=- kept, the rest '_'."""
    return re.sub(r"[^A-Za-z0-9._=-]+", "_", text).strip("_") or "run"


# ---------------------------------------------------------------- option values

def parse_range(text: str, option: str, minimum: int = 0) -> tuple[int, int]:
    """'A-B' or 'A' -> (A, B), integers, minimum <= A <= B."""
    match = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", text)
    if not match:
        raise BatchError(f"{option} {text!r}: expected A-B or A (integers)")
    lo = int(match.group(1))
    hi = int(match.group(2)) if match.group(2) is not None else lo
    if lo < minimum or hi < lo:
        raise BatchError(f"{option} {text!r}: expected {minimum} <= A <= B")
    return lo, hi


def split_values(text: str) -> list[str]:
    """V1,V2,... split at the commas outside brackets, so a value may be a YAML list
    (`world.friction=[0.5,1.0],[0.8,1.2]`)."""
    values, depth, start = [], 0, 0
    for k, ch in enumerate(text):
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            values.append(text[start:k].strip())
            start = k + 1
    values.append(text[start:].strip())
    return values


def parse_grid(items) -> list[tuple[str, list[str]]]:
    """--grid KEY=V1,V2 items -> [(key, [values])]; each key once."""
    grid, seen = [], set()
    for item in items:
        key, eq, values = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise BatchError(f"--grid {item!r}: expected KEY=V1,V2,...")
        values = split_values(values)
        if any(v == "" for v in values):
            raise BatchError(f"--grid {item!r}: an empty value")
        if key in seen:
            raise BatchError(f"--grid {key}: given twice")
        seen.add(key)
        grid.append((key, values))
    return grid


def setups_of(text: str, option: str = "--random-tables") -> list[str]:
    setups = [s.strip() for s in text.split(",") if s.strip()]
    for s in setups:
        if s not in SETUPS:
            raise BatchError(f"{option}: unknown arm setup {s!r} ({', '.join(SETUPS)})")
    return setups


def world_overrides(noise: str, randomize: bool) -> list[str]:
    """--set items that give a run the camera model of --noise ('' keeps the scenario's) and
    the uncertain world of --randomize."""
    from rearrange_drake.sensor_noise import PRESETS
    if noise and noise not in PRESETS:
        raise BatchError(f"--noise: unknown preset {noise!r} (known: {', '.join(PRESETS)})")
    items = [f"camera.noise={noise}"] if noise else []
    if randomize:
        items += [f"world.{key}={value}" for key, value in RANDOM_WORLD.items()]
    return items


# ---------------------------------------------------------------- runs

def object_count(seed: int, objects=DEFAULT_OBJECTS) -> int:
    """A random table's object count: MIN + seed % (MAX - MIN + 1), so consecutive seeds
    cover the range evenly and the default 3-6 is bench e2e's 3 + seed % 4."""
    lo, hi = objects
    return lo + seed % (hi - lo + 1)


def random_table(setup: str, seed: int, duration: float, objects=DEFAULT_OBJECTS,
                 min_gap: float | None = None, touching: float | None = None) -> dict:
    """A random table's scenario (raw YAML data): object_count(seed, objects) objects, or as
    many as the setup's reach holds, seeded; at most `duration` simulated seconds (0: the automatic cap); min_gap and touching
    as random_objects' keys (None: the scenario's defaults, 0.02 m and 0)."""
    spread = {"count": object_count(seed, objects)}
    if objects != DEFAULT_OBJECTS:
        # a setup whose reach is full holds fewer objects than asked (bench e2e --objects 8-15
        # on one UR3); the default tables stay key for key those of earlier versions.
        spread["up_to"] = True
    if min_gap is not None:
        spread["min_gap"] = min_gap
    if touching is not None:
        spread["touching"] = touching
    return {"name": f"random_{setup}_{seed}", "seed": seed, "robots": SETUPS[setup],
            "random_objects": spread, "simulation": {"max_duration": duration},
            "outputs": {"replay": False}}


def scenario_files(patterns) -> list[Path]:
    """Each SCENARIO argument: a file, a folder (its *.yaml) or a glob; in the given order,
    each file once."""
    files: list[Path] = []
    for pattern in patterns:
        path = Path(pattern)
        if path.is_dir():
            found = sorted(path.glob("*.yaml"))
        elif path.is_file():
            found = [path]
        else:
            found = [Path(p) for p in sorted(globbing.glob(pattern, recursive=True))
                     if Path(p).is_file()]
        if not found:
            raise BatchError(f"{pattern}: no such scenario file (nor a folder or a glob "
                             f"that finds one)")
        files += [p.absolute() for p in found if p.absolute() not in files]
    return files


def file_raw(path: Path) -> dict:
    """A scenario file's raw data (ScenarioError naming the file where it is not a mapping)."""
    from rearrange_drake.scenario import ScenarioError, read_yaml
    raw = read_yaml(path)
    if not isinstance(raw, dict):
        raise ScenarioError(f"{path}: the top level must be a mapping of keys")
    return raw


def build_runs(files=(), tables=(), overrides=(), grid=(), keep: str = "") -> list[RunSpec]:
    """Every run of a batch, validated (ScenarioError names the file and key before anything
    runs).

    files: scenario paths, each run with `outputs.replay=false` and then `overrides`;
    tables: (setup, raw scenario data) of random tables, `overrides` applied too;
    grid: [(key, [values])], every run once per combination of values, applied last;
    keep: a folder for each run's outputs (one subfolder per run), "" for none."""
    from rearrange_drake.scenario import apply_overrides, scenario_from_dict
    bases = [(FILE_SETUP, file_raw(p), str(p), ["outputs.replay=false", *overrides])
             for p in files]
    bases += [(setup, raw, f"<batch {raw.get('name', 'random table')}>", list(overrides))
              for setup, raw in tables]
    combos = list(itertools.product(*[[(k, v) for v in values] for k, values in grid]))
    runs = []
    for setup, raw, source, items in bases:
        for combo in combos:
            data = apply_overrides(raw, [*items, *(f"{k}={v}" for k, v in combo)], source)
            scenario = scenario_from_dict(apply_overrides(data, ()), source)  # validates
            data["name"] = scenario.name  # a file without one is named by its stem
            runs.append(RunSpec(scenario.name, setup, scenario.seed, tuple(combo), data,
                                source))
    seen = {}
    for r in runs:
        if r.key in seen:
            raise BatchError(f"two runs share the key {r.key!r} ({seen[r.key]} and "
                             f"{r.source}): give the scenarios different names or seeds")
        seen[r.key] = r.source
    if keep:
        names = [slug("__".join([r.case, *(f"{k}={v}" for k, v in r.grid)])) for r in runs]
        if len(set(names)) < len(names):  # e.g. one file run with several seeds
            names = [slug(r.key.replace("|", "__")) for r in runs]
        runs = [dc.replace(r, keep=str(Path(keep) / n)) for r, n in zip(runs, names)]
    return runs
