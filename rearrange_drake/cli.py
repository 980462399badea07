"""The `rearrange-drake` command: run a scenario, run a batch of them, run a benchmark, list or
add demonstrations.

Exit status: 0 a run that ended with every reachable object within tolerance (and every other
command that succeeded); 2 bad input (one line on stderr naming the file, key or option,
nothing written); 3 a run that ended otherwise (report.ENDINGS, report.json's `ending`).
"""

import argparse
import json
import sys
from pathlib import Path

EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """argparse, with a bad argument as one line on stderr and exit 2 (argparse's own
    error prints the usage first; test_cli: test_bad_bench_arguments_are_one_line)."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see --help)\n")


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Shows each option's default (those that have one), and a description as written."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default  # 0 is a default to show; False (a flag) and None are not
        if action.option_strings and not (default is None or default is False or default in ("", [])
                                          or default == argparse.SUPPRESS) \
                and "%(default)" not in text:
            text += " (default: %(default)s)"
        return text


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="rearrange-drake", formatter_class=_HelpFormatter,
                     description="Tidy a table the way a person would, in Drake.",
                     epilog="exit status: 0 done (every reachable object within tolerance), "
                            "2 bad input, 3 a run that ended otherwise")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="simulate a scenario and write its outputs",
                         formatter_class=_HelpFormatter,
                         description="Simulates a scenario until the robot is done, at most "
                                     "simulation.max_duration (by default\n30 s + 30 s per "
                                     "object), and writes report.json, report.html, the "
                                     "figures and replay.html.\n\nexit status: 0 every "
                                     "reachable object within tolerance; 2 bad input; 3 the run "
                                     "ended\notherwise (time_limit, max_rounds, no_goal, or an "
                                     "object left out of tolerance).")
    run.add_argument("scenario", help="scenario YAML file")
    run.add_argument("--out", help="output folder (default: out/<scenario name>); a previous "
                                   "run's outputs there are replaced")
    run.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="KEY=VALUE",
                     help="override a scenario key, e.g. simulation.max_duration=60")
    run.add_argument("--quiet", action="store_true",
                     help="no progress on stderr (without a terminal: one line per phase)")

    demos = sub.add_parser("demos", help="list or add LfD demonstrations")
    dsub = demos.add_subparsers(dest="demos_command", required=True, parser_class=_Parser)
    dsub.add_parser("list", help="the datasets and how many demonstrations each holds")
    add = dsub.add_parser("add", help="validate CSV files (t,x,y in metres, table frame) and "
                                      "add them to a dataset")
    add.add_argument("csv", nargs="+", help="demonstration files")
    add.add_argument("--dataset", required=True, help="e.g. left_to_right_long")
    add.add_argument("--into", help="datasets folder (default: the package's lfd/data)")

    from rearrange_drake.batch import command as batch_command
    batch = sub.add_parser("batch", help="run many scenarios on an engine (local processes "
                                         "or Ray), results.jsonl and a summary",
                           formatter_class=_HelpFormatter,
                           description=batch_command.DESCRIPTION)
    batch_command.add_arguments(batch)

    from rearrange_drake import bench
    b = sub.add_parser("bench", help="run a benchmark, print a table, optionally write JSON",
                       formatter_class=_HelpFormatter,
                       description="benchmarks (rearrange-drake bench NAME --help for one):\n"
                                   + "\n".join(f"  {name:13s} {bench.summary(name)}"
                                               for name in bench.BENCHMARKS))
    bsub = b.add_subparsers(dest="benchmark", required=True, parser_class=_Parser)
    for name in bench.BENCHMARKS:
        module = bench.load(name)
        p = bsub.add_parser(name, help=bench.summary(name), description=module.__doc__,
                            formatter_class=_HelpFormatter)
        p.add_argument("--json", help="write the result here")
        p.add_argument("--quiet", action="store_true",
                       help="no progress on stderr (without a terminal: a line per run)")
        module.add_arguments(p)
    return parser


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "run":
        return _run(args)
    if args.command == "demos":
        return _demos(args)
    if args.command == "batch":
        return _batch(args)
    return _bench(args)


def _error(message: str) -> int:
    print(f"rearrange-drake: error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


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
        return _error(str(e))


def _quiet_drake(quiet: bool) -> None:
    if quiet:  # pydrake logs through Python's logging, e.g. Meshcat's "listening" line
        import logging
        logging.getLogger("drake").setLevel(logging.WARNING)


def _run(args) -> int:
    from rearrange_drake.scenario import ScenarioError, load_scenario
    try:
        scenario = load_scenario(args.scenario, args.overrides)
    except ScenarioError as e:
        return _error(str(e))
    from rearrange_drake.run import OutputError, check_out_dir
    out = Path(args.out) if args.out else Path("out") / scenario.name
    try:  # before anything is simulated (test_cli: test_a_bad_out_folder_is_found_at_once)
        check_out_dir(out)
    except OutputError as e:
        return _error(f"--out {e}")
    from rearrange_drake.perception.yolo import YoloError
    from rearrange_drake.progress import Progress
    from rearrange_drake.run import run_scenario
    _quiet_drake(args.quiet)
    try:
        report = run_scenario(scenario, out, Progress(enabled=not args.quiet))
    except YoloError as e:
        return _error(f"{scenario.source}: perception.weights: {e}")
    print(report.summary(out))
    return report.exit_status


def _batch(args) -> int:
    from rearrange_drake import bench
    from rearrange_drake.batch import command, summary
    from rearrange_drake.batch.results import RESULTS, SUMMARY
    from rearrange_drake.batch.runs import BatchError
    from rearrange_drake.progress import Progress
    from rearrange_drake.scenario import ScenarioError
    _quiet_drake(args.quiet)
    args.progress = Progress(enabled=not args.quiet)
    out = Path(args.out)
    try:
        res, outcome = command.run(args)
    except (ScenarioError, BatchError) as e:
        return _error(str(e))
    except KeyboardInterrupt:  # every finished run is in results.jsonl already
        print(f"rearrange-drake: batch interrupted; the runs that finished are in "
              f"{out / RESULTS}: --resume goes on", file=sys.stderr)
        return 130
    print(bench.format_table(res))
    print(summary.report(res))
    print(f"{outcome.asked} runs: {len(outcome.records)} with figures, {len(outcome.failed)} "
          f"failed on every try, {outcome.skipped} from an earlier batch; "
          f"{out / RESULTS}, {out / SUMMARY}")
    return 0 if outcome.lost == 0 else 3


def _bench(args) -> int:
    from rearrange_drake import bench
    from rearrange_drake.progress import Progress
    from rearrange_drake.scenario import ScenarioError
    module = bench.load(args.benchmark)
    if args.json:  # before the benchmark runs, not after
        from rearrange_drake.run import OutputError, check_out_dir
        if Path(args.json).is_dir():
            return _error(f"--json {args.json}: is a folder; give a file name")
        try:
            check_out_dir(Path(args.json).absolute().parent)
        except OutputError as e:
            return _error(f"--json {args.json}: {e}")
    _quiet_drake(args.quiet)
    args.progress = Progress(enabled=not args.quiet)
    from rearrange_drake.batch.runs import BatchError
    try:
        res = module.run(args)
    except (ScenarioError, FileNotFoundError, bench.BenchArgumentError, BatchError) as e:
        return _error(str(e))
    except KeyboardInterrupt:  # bench e2e --out DIR: its finished runs are in results.jsonl
        print("rearrange-drake: interrupted", file=sys.stderr)
        return 130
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
