"""The ``movo`` command line.

``movo fit|validate|test|predict`` are Lightning's CLI (:mod:`movo.lightning.cli`); ``movo eval``,
``movo prepare`` and ``movo export`` are plain argparse programs that sit beside it. Each subcommand's
module is imported only when it is used, so ``movo eval`` starts without importing Lightning.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Sequence

from movo import __version__

#: subcommand -> (module, function, one-line help). The function takes the remaining arguments.
SUBCOMMANDS: dict[str, tuple[str, str, str]] = {
    "fit": ("movo.lightning.cli", "lightning_main", "train a pose network (LightningCLI)"),
    "validate": ("movo.lightning.cli", "lightning_main", "validate a checkpoint (LightningCLI)"),
    "test": ("movo.lightning.cli", "lightning_main", "test a checkpoint (LightningCLI)"),
    "predict": ("movo.lightning.cli", "lightning_main", "predict trajectories (LightningCLI)"),
    "eval": ("movo.metrics.cli", "main", "KITTI t_rel/r_rel, RPE and ATE of trajectory files"),
    "prepare": ("movo.data.prepare", "main", "precompute flow and depth for a dataset into a cache"),
    "export": ("movo.lightning.export_cli", "main", "export a trained network to ONNX / TorchScript"),
    "odometry": ("movo.vo.cli", "main", "visual odometry of whole sequences, resumable, with metrics"),
    "experiment": ("movo.experiments.cli", "main", "run, resume and tabulate the paper's experiments"),
    "demo": ("movo.demo", "main", "motion maps of a synthetic camera motion, printed per DoF"),
}


def _usage() -> str:
    lines = ["usage: movo <command> [options]", "", "commands:"]
    lines += [f"  {name:<10} {help_}" for name, (_, _, help_) in SUBCOMMANDS.items()]
    lines += ["", "Run 'movo <command> --help' for the options of a command."]
    return "\n".join(lines)


def main(args: Sequence[str] | None = None) -> object:
    """Entry point of the ``movo`` console script and of ``python -m movo``.

    Args:
        args: the command line without the program name; ``None`` reads ``sys.argv[1:]``.

    Returns:
        Whatever the subcommand returns (a ``LightningCLI`` for the Lightning subcommands).
    """
    argv = list(sys.argv[1:] if args is None else args)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        if not argv:
            raise SystemExit(2)
        return None
    if argv[0] in ("-V", "--version"):
        print(f"movo {__version__}")
        return None
    command, rest = argv[0], argv[1:]
    if command not in SUBCOMMANDS:
        print(f"movo: unknown command {command!r}\n\n{_usage()}", file=sys.stderr)
        raise SystemExit(2)
    module_name, function_name, _ = SUBCOMMANDS[command]
    if function_name == "lightning_main" and ("-h" in rest or "--help" in rest or sys.stderr.isatty()):
        # importing Lightning takes seconds (10 s and more on a loaded machine): say so at once
        print(f"movo {command}: loading Lightning ...", file=sys.stderr, flush=True)
    function = getattr(importlib.import_module(module_name), function_name)
    if function_name == "lightning_main":
        return _lightning(function, command, rest)
    return function(rest)


def _lightning(function: Callable[[list[str]], object], command: str, rest: list[str]) -> object:
    """A Lightning subcommand, its configuration errors printed alone (no jsonargparse report, no
    traceback) with exit status 2."""
    try:
        return function([command, *rest])
    except (ValueError, FileNotFoundError, TypeError) as error:
        from movo.lightning.cli import user_error

        cause = user_error(error)
        if cause is None:
            raise
        print(f"movo {command}: error: {cause}", file=sys.stderr)
        raise SystemExit(2) from None


def console_main() -> int:
    """The ``movo`` console script and ``python -m movo``: :func:`main` with an integer exit status.

    :func:`main` returns the subcommand's result (e.g. the ``LightningCLI`` object, useful in tests and
    notebooks); a console script must return an exit status instead, or ``sys.exit`` prints the object
    and exits with 1.
    """
    try:
        result = main()
        sys.stdout.flush()
    except BrokenPipeError:
        # ``movo ... | head``: the reader left; exit quietly like other command-line tools do.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    return result if isinstance(result, int) and not isinstance(result, bool) else 0
