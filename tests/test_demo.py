"""Tests of ``movo demo``: it runs, and a single-DoF motion reads back exactly in its map."""

from __future__ import annotations

import pytest

from movo.cli import main as movo_main
from movo.demo import main


def _rows(output: str) -> dict[str, list[float]]:
    rows = {}
    for line in output.splitlines():
        parts = line.split()
        if len(parts) == 6 and parts[0] in ("t_x", "t_y", "t_z|x", "t_z|y", "r_x", "r_y", "r_z"):
            rows[parts[0]] = [float(p) for p in parts[1:]]
    return rows


def test_demo_default_motion_runs(capsys):
    assert main([]) == 0
    rows = _rows(capsys.readouterr().out)
    assert len(rows) == 7 and all(valid > 1000 for *_, valid in rows.values())


@pytest.mark.parametrize(
    ("motion", "channel", "value"),
    [(["0", "0", "0", "0", "0.05", "0"], "r_y", 0.05), (["0", "0", "0.8", "0", "0", "0"], "t_z|x", 0.8)],
)
def test_demo_single_dof_reads_back(capsys, motion, channel, value):
    movo_main(["demo", *motion, "--size", "24", "40"])
    median, truth, difference, deviation, _ = _rows(capsys.readouterr().out)[channel]
    assert truth == value and abs(median - value) < 1e-6 and abs(difference) < 1e-6 and deviation < 1e-9


def _claimed(output: str, start: str) -> set[str]:
    (line,) = [line for line in output.splitlines() if line.startswith(start)]
    names = line.split(":")[-1].strip().rstrip(".")
    return set() if names == "none" else set(names.split(", "))


@pytest.mark.parametrize(
    "motion",
    [
        ["0", "0", "1", "0", "0", "0"],
        ["0", "0", "0", "0", "0.05", "0"],
        ["0.3", "0.2", "0", "0", "0", "0"],
        [],
    ],
)
def test_demo_conclusion_agrees_with_its_numbers(capsys, motion):
    main([*motion, "--size", "24", "40"])
    output = capsys.readouterr().out
    rows = _rows(output)
    exact = _claimed(output, "Maps equal to their DoF at every valid pixel")
    assert exact == {name for name, (*_, deviation, _) in rows.items() if deviation < 1e-9}
    if len(exact) < 7:
        assert _claimed(output, "Maps that the motion leaks into") == set(rows) - exact
    if motion == ["0", "0", "1", "0", "0", "0"]:
        # forward motion reads back in both t_z maps; t_x (radial flow) and r_y are not 0
        assert {"t_z|x", "t_z|y"} <= exact and not {"t_x", "r_y"} & exact
        assert rows["t_x"][3] > 0.1 and rows["r_y"][3] > 1e-3


def test_demo_rejects_a_motion_of_wrong_length():
    with pytest.raises(SystemExit):
        main(["0.1", "0.2"])
