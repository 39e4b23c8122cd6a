"""The ``movo`` dispatcher: usage, unknown commands, version, ``python -m movo``."""

import subprocess
import sys

import pytest

import movo
from movo.cli import SUBCOMMANDS, main


def test_no_arguments_prints_usage_and_exits_2(capsys):
    with pytest.raises(SystemExit) as info:
        main([])
    assert info.value.code == 2
    out = capsys.readouterr().out
    for name in SUBCOMMANDS:
        assert name in out


def test_unknown_command_names_it(capsys):
    with pytest.raises(SystemExit) as info:
        main(["frobnicate"])
    assert info.value.code == 2
    assert "'frobnicate'" in capsys.readouterr().err


def test_version(capsys):
    main(["--version"])
    assert capsys.readouterr().out.strip() == f"movo {movo.__version__}"


def test_python_dash_m_is_the_console_script():
    result = subprocess.run([sys.executable, "-m", "movo", "--version"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"movo {movo.__version__}"


def test_console_script_exit_status_is_an_integer(monkeypatch):
    """A subcommand returning an object (LightningCLI does) must not become exit status 1."""
    from movo import cli

    monkeypatch.setattr(cli.sys, "argv", ["movo", "--version"])
    assert cli.console_main() == 0
    monkeypatch.setitem(cli.SUBCOMMANDS, "demo", ("builtins", "list", "returns a list"))
    monkeypatch.setattr(cli.sys, "argv", ["movo", "demo"])
    assert cli.console_main() == 0
    monkeypatch.setitem(cli.SUBCOMMANDS, "demo", ("builtins", "len", "returns an int"))
    monkeypatch.setattr(cli.sys, "argv", ["movo", "demo", "x"])
    assert cli.console_main() == 1  # len(["x"]): an int result is the exit status


def test_closed_output_pipe_exits_quietly():
    """``movo ... | head``: the reader leaves early; no traceback, a non-zero status."""
    process = subprocess.Popen(
        [sys.executable, "-m", "movo", "--version"], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    process.stdout.close()  # before the child writes
    stderr = process.stderr.read().decode()
    assert process.wait(timeout=60) == 1
    assert "Traceback" not in stderr and "BrokenPipeError" not in stderr


#: ``movo <command> --help`` imports none of these (what takes seconds to import): command -> modules.
LIGHT_HELP = {
    None: ("lightning", "torch"),  # movo --help
    "eval": ("lightning", "torch"),
    "experiment": ("lightning", "torch"),
    "demo": ("lightning", "torch"),
    "export": ("lightning", "torch"),
    "prepare": ("lightning", "torch"),
    # its --method and --flow choices are movo.vo.pipeline.METHODS and movo.data.FLOW_ESTIMATORS, whose
    # modules import torch: the names are read from their owners, not copied
    "odometry": ("lightning",),
}
_HELP_PROBE = """
import json, sys
from movo.cli import main
try:
    main(sys.argv[1:])
except SystemExit as exit:
    assert exit.code in (0, None), exit.code
print(json.dumps(sorted({name.split(".")[0] for name in sys.modules})))
"""


@pytest.mark.parametrize("command", list(LIGHT_HELP), ids=lambda c: f"movo {c or ''} --help")
def test_help_does_not_import_lightning(command):
    import json
    import os
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    argv = ["--help"] if command is None else [command, "--help"]
    result = subprocess.run(
        [sys.executable, "-c", _HELP_PROBE, *argv], capture_output=True, text=True, env=env, check=False
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert "usage" in result.stdout.lower()
    imported = set(json.loads(lines[-1]))
    assert "movo" in imported
    assert not imported & set(LIGHT_HELP[command]), sorted(imported & set(LIGHT_HELP[command]))
