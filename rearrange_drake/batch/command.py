"""`rearrange-drake batch`: its options, and the batch they describe."""

from pathlib import Path

from rearrange_drake.batch.engines import ENGINES, make_engine
from rearrange_drake.batch.runs import (DEFAULT_OBJECTS, BatchError, build_runs, parse_grid,
                                        parse_range, random_table, scenario_files, setups_of,
                                        world_overrides)

DESCRIPTION = """\
Runs many scenarios on an engine and summarises them as bench e2e does: scenario files
(paths, folders or globs), random tables (arm setups x seeds, 3 + seed % 4 objects by
default) and the product of --grid values over every run. Each run is appended to
DIR/results.jsonl as it finishes (its key: case | setup | seed | grid values); a batch
that is stopped goes on with --resume, skipping the runs it finished. DIR/summary.json
holds the benchmark JSON (metrics, targets, cases).

exit status: 0 every run has its figures; 2 bad input (nothing written); 3 some run failed
on every try (its error is in results.jsonl); 130 interrupted (--resume goes on)."""


def add_arguments(parser) -> None:
    from rearrange_drake.bench import count, nonnegative_float, share
    parser.add_argument("scenarios", nargs="*", metavar="SCENARIO|GLOB",
                        help="scenario files, folders of them, or globs ('scenarios/*.yaml')")
    parser.add_argument("--random-tables", default="", metavar="SETUP[,SETUP]",
                        help="random tables for these arm setups: ur3, tiago, both")
    parser.add_argument("--seeds", default="0-19", metavar="A-B",
                        help="the random tables' seeds, A to B inclusive")
    parser.add_argument("--objects", default=f"{DEFAULT_OBJECTS[0]}-{DEFAULT_OBJECTS[1]}",
                        metavar="MIN-MAX", help="objects on a random table: MIN + seed %% "
                                                "(MAX - MIN + 1)")
    parser.add_argument("--min-gap", type=nonnegative_float, default=0.02, metavar="G",
                        help="random tables' clearance between footprints, m "
                             "(random_objects.min_gap)")
    parser.add_argument("--touching", type=share, default=0.0, metavar="SHARE",
                        help="share of a random table's objects placed against a neighbour "
                             "(random_objects.touching)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override a scenario key in every run")
    parser.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                        help="run everything once per value (several --grid: per combination)")
    parser.add_argument("--noise", default="",
                        help="camera model preset of every run: none, kinect, d435 (default: "
                             "each scenario's own)")
    parser.add_argument("--randomize", action="store_true",
                        help="an uncertain world in every run (masses, centres of mass, sizes, "
                             "frictions, table height)")
    parser.add_argument("--engine", choices=ENGINES, default="local",
                        help="local: processes of this machine; ray: a Ray cluster")
    parser.add_argument("--address", default=None, metavar="auto|HOST:PORT",
                        help="the Ray cluster to use (default: a local Ray started for the "
                             "batch, loopback only)")
    parser.add_argument("--jobs", type=count, default=0,
                        help="runs at once (0: one per core of the machine or cluster)")
    parser.add_argument("--out", default="out/batch", metavar="DIR",
                        help="folder for results.jsonl and summary.json")
    parser.add_argument("--resume", action="store_true",
                        help="go on with DIR's results.jsonl: skip the runs it finished")
    parser.add_argument("--retries", type=count, default=1,
                        help="runs again a run that raised, this many times")
    parser.add_argument("--run-timeout", type=nonnegative_float, default=3600.0, metavar="S",
                        help="wall seconds a run may take before it is stopped (0: no limit)")
    parser.add_argument("--keep", action="store_true",
                        help="keep each run's outputs (report.json, figures) in DIR/runs/")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress on stderr (without a terminal: a line per run)")


def table_options(args):
    """(objects range, min_gap or None, touching or None) of --objects, --min-gap,
    --touching: None where an option keeps random_objects' default, so that default tables
    are the same scenario data as before these options."""
    from rearrange_drake.scenario import RandomObjects
    objects = parse_range(args.objects, "--objects")
    defaults = RandomObjects()
    min_gap = None if args.min_gap == defaults.min_gap else args.min_gap
    touching = None if args.touching == defaults.touching else args.touching
    return objects, min_gap, touching


def runs_of(args) -> list:
    """The batch's runs (RunSpecs), every scenario validated."""
    overrides = [*world_overrides(args.noise, args.randomize), *args.overrides]
    grid = parse_grid(args.grid)
    files = scenario_files(args.scenarios) if args.scenarios else []
    tables = []
    if args.random_tables:
        setups = setups_of(args.random_tables)
        lo, hi = parse_range(args.seeds, "--seeds")
        objects, min_gap, touching = table_options(args)
        tables = [(setup, random_table(setup, seed, 0.0, objects, min_gap, touching))
                  for setup in setups for seed in range(lo, hi + 1)]
    if not files and not tables:
        raise BatchError("nothing to run: give scenario files or --random-tables")
    keep = str(Path(args.out) / "runs") if args.keep else ""
    return build_runs(files, tables, overrides, grid, keep)


def run(args):
    """The batch of the command line: (benchmark JSON, outcome). BatchError / ScenarioError
    before anything is written where the input is bad."""
    from rearrange_drake.batch.results import SUMMARY, write_json
    from rearrange_drake.batch.runner import run_batch
    from rearrange_drake.batch.summary import result
    runs = runs_of(args)
    engine = make_engine(args.engine, args.jobs, args.address)
    outcome = run_batch(runs, Path(args.out), engine, retries=args.retries,
                        run_timeout=args.run_timeout, resume=args.resume,
                        progress=getattr(args, "progress", None), label="batch")
    res = result("batch", outcome.records, {"runs_lost": outcome.lost,
                                            "runs_failed": len(outcome.failed)},
                 outcome.info())
    write_json(Path(args.out) / SUMMARY, res)
    return res, outcome
