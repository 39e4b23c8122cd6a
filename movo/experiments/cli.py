"""``movo experiment``: run, resume, list and tabulate the paper's experiment tables.

Examples::

    movo experiment run examples/experiments/indoor.yaml                  # the whole table, resumable
    movo experiment run examples/experiments/indoor.yaml --only 'gated_*' least_squares
    movo experiment run examples/experiments/indoor.yaml --smoke          # CI-sized
    movo experiment run examples/experiments/indoor.yaml --profile preliminary --set training.max_epochs=5
    movo experiment table examples/experiments/indoor.yaml                # Markdown mean ± std
    movo experiment list examples/experiments/indoor.yaml                 # runs and their status
    movo experiment validate examples/experiments/*.yaml                  # build every configuration
    movo experiment real examples/experiments/outdoor.yaml --dataset kitti --root PATH   # real frames
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from movo._atomic import write_text_atomic
from movo.experiments.spec import load_table

__all__ = ["main"]


def _add_table_arguments(parser: argparse.ArgumentParser, many: bool = False) -> None:
    parser.add_argument("table", nargs="+" if many else None, help="experiment table YAML")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--smoke", action="store_true", help="the table's 'smoke' profile (CI size)")
    group.add_argument("--profile", help="apply one of the table's profiles (e.g. 'preliminary')")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY.PATH=VALUE",
        help="override a table entry (YAML value), e.g. training.max_epochs=5 (repeat)",
    )


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="movo experiment", description="Run and tabulate experiment tables (examples/experiments)."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a table's runs (finished runs are skipped, killed runs resume)")
    _add_table_arguments(run)
    run.add_argument("--out", help="output folder (default runs/experiments/<name>[_<profile>])")
    run.add_argument("--only", nargs="+", metavar="PATTERN", help="configuration names or run ids (globs)")
    run.add_argument("--max-runs", type=int, help="stop after this many runs (rerun to continue)")
    run.add_argument("--threads", type=int, help="torch CPU threads")
    run.add_argument("--progress", action="store_true", help="Lightning progress bars")
    run.add_argument("--no-table", action="store_true", help="do not aggregate at the end")
    for name in ("table", "aggregate"):
        table = sub.add_parser(name, help="write <out>/table.md (mean ± std over seeds) and print it")
        _add_table_arguments(table)
        table.add_argument("--out", help="output folder of the runs")
        table.add_argument("--output", help="also write the Markdown to this file")
        table.add_argument("--no-plots", action="store_true", help="skip the trajectory plots")
    listing = sub.add_parser("list", help="list a table's runs and their status")
    _add_table_arguments(listing)
    listing.add_argument("--out", help="output folder of the runs")
    real = sub.add_parser(
        "real", help="evaluate a table's finished runs on real KITTI / TUM frames (movo.experiments.real)"
    )
    _add_table_arguments(real)
    real.add_argument("--dataset", required=True, choices=["kitti", "tum"], help="the reader to use")
    real.add_argument("--root", required=True, help="the dataset folder (a KITTI or TUM sequence folder)")
    real.add_argument("--out", help="output folder of the runs")
    real.add_argument("--only", nargs="+", metavar="PATTERN", help="configuration names or run ids (globs)")
    real.add_argument("--threads", type=int, help="torch CPU threads")
    validate = sub.add_parser("validate", help="check tables and build every configuration's model")
    _add_table_arguments(validate, many=True)
    return parser


def _load(args: argparse.Namespace, path: str):
    profile = "smoke" if args.smoke else args.profile
    return load_table(path, profile=profile, overrides=args.overrides)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``movo experiment`` (routed by :mod:`movo.cli`); returns the exit status."""
    parser = _parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        return _dispatch(args)
    except (ValueError, FileNotFoundError, KeyError) as error:
        print(f"movo experiment: error: {error}", file=sys.stderr)
        raise SystemExit(2) from error


def _dispatch(args: argparse.Namespace) -> int:
    # Imported here, not at the top: they import torch and Lightning, which `movo experiment --help` and
    # argument errors do without (tests/test_cli.py checks it).
    from movo.experiments.aggregate import write_table
    from movo.experiments.runner import build_task, run_status, run_table

    if args.command == "validate":
        for path in args.table:
            table = _load(args, path)
            runs = table.runs()
            for run in runs:
                build_task(run)
            print(f"{path}: {len(table.configurations)} configurations, {len(runs)} runs: ok")
        return 0
    table = _load(args, args.table)
    out = Path(args.out) if args.out else table.default_out()
    if args.command == "list":
        for run in table.runs():
            print(f"{run.run_id:<32} {run_status(run, out)}")
        return 0
    if getattr(args, "threads", None) is not None:  # run, real
        import torch  # imported already by the runner above; named here where it is used

        torch.set_num_threads(args.threads)
    if args.command == "run":
        if args.max_runs is not None and args.max_runs < 1:
            raise ValueError(f"--max-runs must be >= 1, got {args.max_runs}")
        run_table(table, out, only=args.only, progress=args.progress, max_runs=args.max_runs)
        if not args.no_table:
            print(write_table(table, out))
        return 0
    if args.command == "real":
        from movo.experiments.real import evaluate_real  # torch and the readers: see above

        print(evaluate_real(table, out, args.dataset, args.root, only=args.only))
        return 0
    markdown = write_table(table, out, plots=not args.no_plots)
    print(markdown)
    if args.output:
        write_text_atomic(args.output, markdown)
    return 0
