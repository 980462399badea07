"""bench e2e: whole runs in physics, every scenario in scenarios/ and seeded random tables.

Each case is `run_scenario` as the `run` command does it (no replay page): perception,
imagination, planning and execution with closed-loop corrections. Random tables hold 3-6
objects (3 + seed % 4; --objects MIN-MAX: MIN + seed % (MAX - MIN + 1)) from the whole
catalogue, for each arm setup (UR3, TIAGo, both), --touching SHARE of them placed against a
neighbour; among each setup's tables at least one needs a buffer move: if none of the drawn
seeds does, seeds are scanned (a bounded search) for one whose first plan holds a buffer
move, and it replaces the last table.

Errors are against the imagined goal, in the plant (not as observed). The runs are a batch
(rearrange_drake/batch/): on --engine local (processes) or ray, --jobs at once, each
single-threaded, every result appended to OUT/results.jsonl as it finishes (--out DIR keeps
it, and --resume goes on with it).

How issue 19's figures are measured:
- realtime_factor_median: per run simulated / wall seconds, the median over runs; one run per
  core with --jobs equal to the cores.
- robot_s_per_object_median: per run the moves' simulated seconds (t_end - t_start of each,
  summed over the arms) over the distinct objects moved; the median over runs that moved one.
- scaling_2_workers: calibration batches apart from the cases, of --scaling-runs identical short
  runs (copies of one UR3 table of 3 objects, seed SCALING_SEED, at most SCALING_DURATION
  simulated s, a noise-free camera; copies, so that each worker gets the same work: tables of
  different seeds end at different times, and 4 runs of unequal length measure how they pack
  onto 2 workers, not throughput), run as four batches, each on a fresh --scaling-engine, with
  2, 1, 1 and 2 workers (in that order, so that a machine whose speed drifts steadily weighs
  on both alike); a batch's wall seconds run from its first run submitted to its last result
  (its engine started, its workers ready: engines.py; their per-process caches not yet
  filled); throughput is the runs over the wall seconds of the two batches of that many
  workers together, and scaling_2_workers the 2-worker throughput over the 1-worker one. Its
  runs are under `batch.scaling`, not among the cases.
- runs_lost: runs asked for minus runs with figures in results.jsonl after every retry,
  over the cases, the calibration batches and the fault drill (a run that failed on every
  try is lost). The drill (batch/drill.py, on --scaling-engine; --no-drill leaves it out):
  3 tiny runs by `rearrange-drake batch`, killed with its workers after its first result,
  then resumed with one of its workers killed mid-run; workers_killed says whether the kill
  happened (not where the workers are on another machine). Under `batch.drill`.
- batch.machine (no target): how fast the machine the bench runs on is (not a remote Ray
  cluster's workers), for comparing figures across days and machines (a shared machine's speed
  drifts by a half within the hour):
  reference_s_before and reference_s_after, the wall seconds of machine_reference() just before
  the cases and after everything else; each calibration batch under batch.scaling has its own
  reference_s_before (a scaling ratio measured while the machine's speed moved says little).
"""

import argparse
import math
import tempfile
from pathlib import Path

from rearrange_drake.batch.runs import (RANDOM_WORLD, SETUPS, BatchError, build_runs,  # noqa: F401
                                        parse_range, random_table, setups_of, world_overrides)
from rearrange_drake.batch.summary import TARGETS, report, summarize  # noqa: F401
from rearrange_drake.bench import (BenchArgumentError, count, nonnegative_float, positive_int,
                                   share)

_summary = summarize  # the metrics over runs' figures (batch.summary)
SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
MAX_BUFFER_SEEDS = 20  # seeds scanned at most for a table that needs a buffer move
SCALING_DURATION = 15.0  # simulated s of each calibration run at most
SCALING_OBJECTS = (3, 3)
SCALING_SEED = 0  # the calibration table: every calibration run is a copy of it
REFERENCE_SCENARIO = SCENARIOS / "cutlery_ur3.yaml"
REFERENCE_S = 1.0  # simulated s of the machine reference (its plant's steps only)
REFERENCE_REPEATS = 3


def add_arguments(parser) -> None:
    parser.add_argument("--scenarios", default=str(SCENARIOS),
                        help="folder of scenario files, each run once ('' for none)")
    parser.add_argument("--tables", type=count, default=20, help="random tables per arm setup")
    parser.add_argument("--setups", default="ur3,tiago,both",
                        help="comma-separated arm setups for the random tables: ur3, tiago, both")
    parser.add_argument("--seed", type=int, default=0, help="first random table's seed")
    parser.add_argument("--objects", default="3-6", metavar="MIN-MAX",
                        help="objects on a random table: MIN + seed %% (MAX - MIN + 1)")
    parser.add_argument("--min-gap", type=nonnegative_float, default=0.02, metavar="G",
                        help="random tables' clearance between footprints, m")
    parser.add_argument("--touching", type=share, default=0.0, metavar="SHARE",
                        help="share of a random table's objects placed against a neighbour")
    # The automatic cap grows with the table (30 s + 30 s an object): 15 objects need more
    # than the 200 s every run had before.
    parser.add_argument("--duration", type=nonnegative_float, default=0.0,
                        help="simulated seconds each run may take at most "
                             "(simulation.max_duration; 0, the default: each run's automatic "
                             "cap, 30 s + 30 s per object)")
    parser.add_argument("--jobs", type=positive_int, default=1,
                        help="runs in parallel (processes or Ray workers)")
    parser.add_argument("--engine", choices=("local", "ray"), default="local",
                        help="where the runs execute: local processes or a Ray cluster")
    parser.add_argument("--address", default=None, metavar="auto|HOST:PORT",
                        help="the Ray cluster of --engine ray and --scaling-engine ray "
                             "(default: a local Ray, loopback only)")
    parser.add_argument("--out", default="", metavar="DIR",
                        help="keep results.jsonl here (default: a temporary folder)")
    parser.add_argument("--resume", action="store_true",
                        help="go on with --out's results.jsonl, skipping its finished runs")
    parser.add_argument("--retries", type=count, default=1,
                        help="runs again a run that raised, this many times")
    parser.add_argument("--run-timeout", type=nonnegative_float, default=3600.0, metavar="S",
                        help="wall seconds a run may take before it is stopped (0: no limit)")
    parser.add_argument("--scaling-runs", type=count, default=4,
                        help="calibration runs for scaling_2_workers (0: not measured)")
    parser.add_argument("--scaling-engine", choices=("local", "ray"), default="ray",
                        help="the engine scaling_2_workers and the fault drill are measured on")
    parser.add_argument("--drill", action=argparse.BooleanOptionalAction, default=True,
                        help="the fault drill: a small batch killed, then resumed with a worker "
                             "killed (batch/drill.py), counted in runs_lost")
    parser.add_argument("--keep", default="", help="folder to keep each run's outputs in")
    parser.add_argument("--noise", default="none",
                        help="camera model preset of every case: none, kinect, d435")
    parser.add_argument("--randomize", action="store_true",
                        help="an uncertain world in every case (RANDOM_WORLD: masses, centres "
                             "of mass, sizes, frictions, table height)")


def first_plan_has_buffer(raw: dict) -> bool:
    """Whether the table's first plan holds a buffer move: the run's own diagram, simulated
    only until that plan exists (the arms park, the camera captures, imagination and the
    planner answer), so the preview is what the run will do."""
    from rearrange_drake.run import build_simulation
    from rearrange_drake.scenario import scenario_from_dict

    _, rearrangement, _, simulator = build_simulation(
        scenario_from_dict(raw, f"<bench e2e {raw['name']}>"))
    context = simulator.get_mutable_context()
    planner_context = rearrangement.planner.GetMyContextFromRoot(context)
    simulator.Initialize()
    for k in range(1, 51):  # bounded: the first plan comes within a few simulated seconds
        simulator.AdvanceTo(0.2 * k)
        plan = rearrangement.planner.GetOutputPort("plan").Eval(planner_context)
        if plan.plan_id > 0:
            return any(m.buffer for m in plan.moves)
    return False


def _table_options(args):
    """(objects range, min_gap, touching) of the options; None keeps random_objects' default,
    so that the default tables are the scenario data of earlier versions."""
    from rearrange_drake.scenario import RandomObjects
    try:
        objects = parse_range(args.objects, "--objects")
    except BatchError as e:
        raise BenchArgumentError(str(e)) from None
    defaults = RandomObjects()
    return (objects, None if args.min_gap == defaults.min_gap else args.min_gap,
            None if args.touching == defaults.touching else args.touching)


def _tables(args, overrides) -> list[tuple]:
    """(setup, raw scenario data) of each random table, the --set overrides applied."""
    from rearrange_drake.scenario import apply_overrides
    try:
        setups = setups_of(args.setups, "--setups")
    except BatchError as e:
        raise BenchArgumentError(str(e)) from None
    objects, min_gap, touching = _table_options(args)
    table = lambda setup, seed: apply_overrides(
        random_table(setup, seed, args.duration, objects, min_gap, touching), overrides)
    tables = []
    for setup in setups:
        drawn = [table(setup, args.seed + k) for k in range(args.tables)]
        if drawn and not any(first_plan_has_buffer(raw) for raw in drawn):
            for k in range(args.tables, args.tables + MAX_BUFFER_SEEDS):
                raw = table(setup, args.seed + k)
                if first_plan_has_buffer(raw):
                    drawn[-1] = raw
                    break
        tables += [(setup, raw) for raw in drawn]
    return tables


def machine_reference() -> float:
    """Wall seconds this machine takes, at best of REFERENCE_REPEATS, to simulate REFERENCE_S
    s of the cutlery table's station alone (the plant's SAP steps with the objects at rest and
    the arm held at home, nothing rendered, no Python system): the same work on every day and
    every version of the planning code, so a run's real-time factor can be read against it."""
    import time

    from rearrange_drake.scenario import load_scenario
    from rearrange_drake.station import home_simulator, make_station
    simulator = home_simulator(make_station(load_scenario(REFERENCE_SCENARIO,
                                                          ["camera.noise=none"])))
    simulator.Initialize()
    best = math.inf
    for k in range(REFERENCE_REPEATS):  # bounded
        start = time.perf_counter()
        simulator.AdvanceTo((k + 1) * REFERENCE_S)
        best = min(best, time.perf_counter() - start)
    return round(best, 4)


def run_case(spec) -> dict:
    """One run (a batch RunSpec) in this process -> its figures (batch.task.run_one)."""
    from rearrange_drake.batch.task import run_one
    return run_one(spec.to_dict())


SCALING_ORDER = (2, 1, 1, 2)  # workers of each calibration batch, in turn


def scaling(engine_name: str, address, runs_n: int, progress=None) -> dict:
    """Throughput of `runs_n` identical short runs in batches of 2, 1, 1 and 2 workers on a
    fresh engine each (see the module's docstring): {"scaling_2_workers", "engine", per
    batch its wall seconds, throughput and runs}."""
    from rearrange_drake.batch.engines import make_engine
    from rearrange_drake.batch.runner import run_batch
    table = random_table("ur3", SCALING_SEED, SCALING_DURATION, SCALING_OBJECTS)
    tables = [("ur3", {**table, "name": f"scaling_{k}"}) for k in range(runs_n)]
    runs = build_runs(tables=tables, overrides=["camera.noise=none"])
    batches, lost = [], 0
    for workers in SCALING_ORDER:  # each on a fresh engine: none finds a worker of another's
        # The machine's speed just before each batch: the ratio means little where it moved.
        reference = machine_reference()
        with tempfile.TemporaryDirectory() as tmp:
            outcome = run_batch(runs, Path(tmp), make_engine(engine_name, workers, address),
                                progress=progress, label=f"bench e2e: scaling, {workers} "
                                                         f"worker{'s' if workers > 1 else ''}")
        lost += outcome.lost
        batches.append({"workers": workers, "reference_s_before": reference,
                        "wall_s": round(outcome.wall_s, 2),
                        "runs_per_hour": round(3600 * len(outcome.records) / outcome.wall_s, 2),
                        "runs": [{k: r[k] for k in ("case", "sim_s", "wall_s", "worker")}
                                 for r in outcome.records]})

    def throughput(workers: int) -> float:  # runs per hour over that many workers' batches
        mine = [b for b in batches if b["workers"] == workers]
        wall = sum(b["wall_s"] for b in mine)
        return 3600 * sum(len(b["runs"]) for b in mine) / wall if wall > 0 else 0.0

    one, two = throughput(1), throughput(2)
    return {"engine": engine_name, "address": address, "runs": runs_n,
            "simulated_s_each": SCALING_DURATION, "lost": lost,
            "runs_per_hour": {"1": round(one, 2), "2": round(two, 2)},
            "scaling_2_workers": two / one if one > 0 else math.nan,
            "batches": batches}


def run(args) -> dict:
    from rearrange_drake.batch.engines import make_engine
    from rearrange_drake.batch.runner import run_batch
    from rearrange_drake.batch.summary import result
    try:
        overrides = world_overrides(args.noise, args.randomize)
    except BatchError as e:
        raise BenchArgumentError(str(e)) from None
    if args.resume and not args.out:
        raise BenchArgumentError("--resume: needs the --out folder of the batch to go on with")
    files = []
    if args.scenarios:
        folder = Path(args.scenarios)
        if not folder.is_dir():
            raise BenchArgumentError(f"--scenarios {folder}: no such folder")
        files = sorted(folder.glob("*.yaml"))
    if args.tables < 0 or args.jobs < 1:
        raise BenchArgumentError("--tables must be >= 0 and --jobs >= 1")
    if not files and args.tables == 0:
        raise BenchArgumentError("nothing to run: --scenarios '' and --tables 0")
    from rearrange_drake.batch.engines import require_ray
    for option, name in (("--engine", args.engine),
                         ("--scaling-engine", args.scaling_engine
                          if args.scaling_runs or args.drill else "")):
        if name == "ray":
            try:
                require_ray()
            except BatchError:
                raise BenchArgumentError(f"{option} ray: Ray is not installed (pip install "
                                         f"'rearrange-drake[ray]')") from None
    if args.address and "ray" not in (args.engine, args.scaling_engine):
        raise BenchArgumentError("--address: only with --engine ray or --scaling-engine ray")
    engine = make_engine(args.engine, args.jobs, args.address if args.engine == "ray" else None)
    if args.out:  # a bad --out before the buffer search simulates anything
        from rearrange_drake.batch.runner import check_out
        check_out(Path(args.out), [], args.resume)
    # --duration is each file's cap too (random tables carry theirs, random_table).
    cap = [f"simulation.max_duration={args.duration}"] if args.duration > 0 else []
    runs = build_runs(files=files, overrides=[*overrides, *cap], keep=args.keep)
    runs += build_runs(tables=_tables(args, overrides), keep=args.keep)
    progress = getattr(args, "progress", None)
    reference_before = machine_reference()
    with tempfile.TemporaryDirectory() as tmp:
        outcome = run_batch(runs, Path(args.out or tmp), engine, retries=args.retries,
                            run_timeout=args.run_timeout, resume=args.resume,
                            progress=progress, label="bench e2e")
    extra = {"runs_lost": outcome.lost, "runs_failed": len(outcome.failed)}
    info = outcome.info()
    if args.scaling_runs:
        calibration = scaling(args.scaling_engine, args.address if args.scaling_engine == "ray"
                              else None, args.scaling_runs, progress)
        extra["scaling_2_workers"] = calibration["scaling_2_workers"]
        extra["runs_lost"] += calibration["lost"]
        info["scaling"] = calibration
    if args.drill:
        from rearrange_drake.batch.drill import fault_drill
        drill = fault_drill(args.scaling_engine, args.address if args.scaling_engine == "ray"
                            else None, progress)
        extra["runs_lost"] += drill["lost"]
        extra["workers_killed"] = drill["workers_killed"]
        info["drill"] = drill
    info["machine"] = {"reference_s_before": reference_before,
                       "reference_s_after": machine_reference(),
                       "reference": f"{REFERENCE_S:g} simulated s of {REFERENCE_SCENARIO.name}'s "
                                    f"station at rest, best of {REFERENCE_REPEATS}"}
    return result("e2e", outcome.records, extra, info)
