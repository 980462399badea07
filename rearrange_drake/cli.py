"""The `rearrange-drake` command: run a scenario, or run a benchmark."""

import argparse
import json
import sys
from pathlib import Path

EXIT_BAD_INPUT = 2


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rearrange-drake",
                                     description="Tidy a table the way a person would, in Drake.")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="simulate a scenario and write its outputs")
    run.add_argument("scenario", help="scenario YAML file")
    run.add_argument("--out", help="output folder (default: out/<scenario name>)")
    run.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE", help="override a scenario key, e.g. simulation.duration=4")
    run.add_argument("--quiet", action="store_true", help="no progress on stderr")

    demos = sub.add_parser("demos", help="list or add LfD demonstrations")
    dsub = demos.add_subparsers(dest="demos_command", required=True)
    dsub.add_parser("list", help="the datasets and how many demonstrations each holds")
    add = dsub.add_parser("add", help="validate CSV files (t,x,y in metres, table frame) and "
                                      "add them to a dataset")
    add.add_argument("csv", nargs="+", help="demonstration files")
    add.add_argument("--dataset", required=True, help="e.g. left_to_right_long")
    add.add_argument("--into", help="datasets folder (default: the package's lfd/data)")

    from rearrange_drake import bench
    b = sub.add_parser("bench", help="run a benchmark, print a table, optionally write JSON")
    bsub = b.add_subparsers(dest="benchmark", required=True)
    for name in bench.BENCHMARKS:
        p = bsub.add_parser(name, help=f"benchmark {name}")
        p.add_argument("--json", help="write the result here")
        bench.load(name).add_arguments(p)
    return parser


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "run":
        return _run(args)
    if args.command == "demos":
        return _demos(args)
    return _bench(args)


def _demos(args) -> int:
    from rearrange_drake.lfd import datasets
    try:
        if args.demos_command == "list":
            root = datasets.DATA_DIR
            for name in datasets.dataset_names():
                print(f"{name:22s} {len(datasets.load_dataset(name, root)):3d} demonstrations")
            return 0
        for path in datasets.add_demonstrations(args.csv, args.dataset, args.into):
            print(f"added {path}")
        return 0
    except datasets.DatasetError as e:
        print(f"rearrange-drake: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT


def _run(args) -> int:
    from rearrange_drake.scenario import ScenarioError, load_scenario
    try:
        scenario = load_scenario(args.scenario, args.overrides)
    except ScenarioError as e:
        print(f"rearrange-drake: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    out = Path(args.out) if args.out else Path("out") / scenario.name
    if out.exists() and not out.is_dir():
        print(f"rearrange-drake: error: --out {out}: exists and is not a folder", file=sys.stderr)
        return EXIT_BAD_INPUT
    from rearrange_drake.perception.yolo import YoloError
    from rearrange_drake.run import Progress, run_scenario
    if args.quiet:  # pydrake logs through Python's logging, e.g. Meshcat's "listening" line
        import logging
        logging.getLogger("drake").setLevel(logging.WARNING)
    try:
        report = run_scenario(scenario, out, Progress(enabled=not args.quiet))
    except YoloError as e:
        print(f"rearrange-drake: error: {scenario.source}: perception.weights: {e}",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    print(report.summary(out))
    return 0


def _bench(args) -> int:
    from rearrange_drake import bench
    from rearrange_drake.scenario import ScenarioError
    module = bench.load(args.benchmark)
    try:
        res = module.run(args)
    except (ScenarioError, FileNotFoundError, bench.BenchArgumentError) as e:
        print(f"rearrange-drake: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(bench.format_table(res))
    if hasattr(module, "report"):  # a benchmark's own view, e.g. beside the paper's table
        print(module.report(res))
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
