"""Aggregation: mean ± std over seeds from the runs' metrics files, in the table's row order."""

from __future__ import annotations

import json
from pathlib import Path

from movo.experiments import load_table, write_table
from movo.experiments.aggregate import format_cell
from movo.experiments.data import write_json_atomic

TABLE = Path(__file__).resolve().parents[2] / "examples" / "experiments" / "indoor.yaml"


def _fake_run(out, run, ate, rpe_t, rpe_r, success, done=True):
    folder = run.folder(out)
    folder.mkdir(parents=True)
    metrics = {
        "run": run.run_id,
        "seed": run.seed,
        "test": {"mean": {"ate": ate, "rpe_t": rpe_t, "rpe_r": rpe_r, "success_rate": success}},
        "training": {"wall_time_s": 60.0},
    }
    write_json_atomic(folder / "metrics.json", metrics)
    if done:
        write_json_atomic(folder / "done.json", {})


def test_mean_and_sample_std_over_seeds(tmp_path):
    table = load_table(TABLE)
    runs = {r.run_id: r for r in table.runs()}
    # ATE 1, 2, 3 -> mean 2, sample std 1; RPE_t 0.1, 0.1, 0.4 -> 0.2 ± sqrt(0.03) = 0.17.
    for seed, ate, rpe_t in ((0, 1.0, 0.1), (1, 2.0, 0.1), (2, 3.0, 0.4)):
        _fake_run(tmp_path, runs[f"gated_motion_maps/seed{seed}"], ate, rpe_t, 1.5, 50.0)
    _fake_run(tmp_path, runs["least_squares/seed0"], 0.25, 0.5, None, 100.0)
    # An unfinished run (no done.json) is not counted.
    _fake_run(tmp_path, runs["gated_flow/seed0"], 9.0, 9.0, 9.0, 0.0, done=False)
    markdown = write_table(table, tmp_path, plots=False)
    mean_table, per_seed_table = _tables(markdown)
    header = mean_table[0]
    assert header == "| Method | ATE (m) | RPE_t (m) | RPE_r (deg) | success (%) | seeds | wall time (min) |"
    rows = mean_table[2:]
    assert [row.split(" | ")[0][2:] for row in rows] == [c.label for c in table.configurations]
    mm = next(row for row in rows if row.startswith("| Gated, motion maps (7 ch) |"))
    assert mm == "| Gated, motion maps (7 ch) | 2 ± 1 | 0.2 ± 0.17 | 1.5 ± 0 | 50 ± 0 | 3 | 3.0 |"
    ls = next(row for row in rows if row.startswith("| Least squares"))
    assert ls.endswith("| 0.25 | 0.5 | — | 100 | 1 | 1.0 |")
    flow = next(row for row in rows if row.startswith("| Gated, flow (2 ch) |"))
    assert flow == "| Gated, flow (2 ch) | — | — | — | — | — | — |"
    summary = json.loads((tmp_path / "table.json").read_text())
    assert summary[2]["metrics"]["ate"] == {"mean": 2.0, "std": 1.0, "n": 3}
    # one seed has no std, an unfinished row no mean: JSON null, not NaN
    ls_json = next(row for row in summary if row["name"] == "least_squares")
    assert ls_json["metrics"]["ate"] == {"mean": 0.25, "std": None, "n": 1}
    assert ls_json["metrics"]["rpe_r"] == {"mean": None, "std": None, "n": 0}
    assert (tmp_path / "table.md").read_text() == markdown
    # Beside mean ± std, every finished run's own values, seeds ascending; unfinished runs not shown.
    assert per_seed_table == [
        "| Method | seed | ATE (m) | RPE_t (m) | RPE_r (deg) | success (%) |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
        "| Gated, motion maps (7 ch) | 0 | 1 | 0.1 | 1.5 | 50 |",
        "| Gated, motion maps (7 ch) | 1 | 2 | 0.1 | 1.5 | 50 |",
        "| Gated, motion maps (7 ch) | 2 | 3 | 0.4 | 1.5 | 50 |",
        f"| {table.configuration('least_squares').label} | 0 | 0.25 | 0.5 | — | 100 |",
    ]
    assert summary[2]["per_seed"]["2"]["rpe_t"] == 0.4 and summary[0]["per_seed"] == {}
    least_squares = next(row for row in summary if row["name"] == "least_squares")
    assert least_squares["per_seed"] == {
        "0": {"ate": 0.25, "rpe_t": 0.5, "rpe_r": None, "success_rate": 100.0}
    }
    # No data folder here: the data version is unknown and the table says so.
    assert "Data version: unrecorded" in markdown
    assert {row["data_version"] for row in summary} == {"unrecorded (no prepared data)"}


def _tables(markdown):
    """The Markdown tables of ``markdown``, each as its list of lines."""
    tables, current = [], []
    for line in [*markdown.splitlines(), ""]:
        if line.startswith("|"):
            current.append(line)
        elif current:
            tables.append(current)
            current = []
    return tables


def test_tables_name_the_recorded_data_version(tmp_path):
    table = load_table(TABLE)
    run = table.runs(["least_squares"])[0]
    _fake_run(tmp_path, run, 0.25, 0.5, 1.0, 100.0)
    write_json_atomic(tmp_path / "data" / "metadata.json", {"settings": {"render_version": 7}})
    markdown = write_table(table, tmp_path, plots=False)
    assert "Data version: render version 7." in markdown
    assert json.loads((tmp_path / "table.json").read_text())[0]["data_version"] == "render version 7"
    # A folder prepared before the version was recorded is "unrecorded", never taken for version 1.
    write_json_atomic(tmp_path / "data" / "metadata.json", {"settings": {"format": 1}})
    assert "Data version: unrecorded." in write_table(table, tmp_path, plots=False)


def test_format_cell():
    assert format_cell(0.123456, 0.0123, 5) == "0.1235 ± 0.012"
    assert format_cell(1.0, float("nan"), 1) == "1"
    assert format_cell(float("nan"), float("nan"), 0) == "—"


def test_plot_representative_leaves_the_users_backend(tmp_path):
    import matplotlib
    import matplotlib.image
    import numpy as np

    from movo.experiments.aggregate import plot_representative
    from movo.metrics import write_trajectory

    table = load_table(TABLE)
    run = next(iter(table.runs()))
    folder = run.folder(tmp_path) / "trajectories"
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, 2, 3] = [0.0, 1.0, 2.0]
    write_trajectory(folder / "ground_truth" / "00.txt", poses)
    poses[:, 0, 3] = 0.1
    write_trajectory(folder / "00.txt", poses)
    write_json_atomic(run.folder(tmp_path) / "done.json", {})
    previous = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        (path,) = plot_representative(table, tmp_path)
        assert matplotlib.get_backend() == "svg"
    finally:
        matplotlib.use(previous)
    assert path == tmp_path / "plots" / "00.png"
    assert matplotlib.image.imread(path).shape == (600, 600, 4)
