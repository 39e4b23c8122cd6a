"""Tables of finished runs: mean ± std over seeds per configuration, in Markdown, in the paper's layout.

One row per configuration (the table's order: the paper's network on each input, the plain-convolution
ablation, the baselines, the classical solver), one column per protocol metric (the mean over the test
sequences of a run), each cell ``mean ± std`` over the finished seeds (sample standard deviation, ``n - 1``;
a single seed shows its value alone), plus the number of seeds and the wall time. Runs not finished show
"—". Below it, a second table gives every finished run's own values (one row per configuration and seed),
so a spread can be read seed by seed. The line above the tables names the data version (the renderer
version the table's data folder records, or "unrecorded" for a folder prepared before it was recorded).
Numbers come only from the runs' ``metrics.json`` files.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from movo._atomic import write_text_atomic
from movo._json import json_safe
from movo.experiments.data import recorded_render_version, write_json_atomic
from movo.experiments.spec import METRIC_LABELS, TableSpec
from movo.metrics.plots import save_figure, top_view_figure
from movo.metrics.trajectory import read_trajectory

__all__ = [
    "collect_results",
    "data_version",
    "format_per_seed_table",
    "format_table",
    "plot_representative",
    "summarize",
    "write_table",
]


def collect_results(table: TableSpec, out: str | os.PathLike) -> dict[str, list[dict[str, Any]]]:
    """``{configuration name: [metrics.json of each finished run]}`` (runs with ``done.json`` only)."""
    results: dict[str, list[dict[str, Any]]] = {}
    for run in table.runs():
        folder = run.folder(out)
        if (folder / "done.json").is_file() and (folder / "metrics.json").is_file():
            results.setdefault(run.configuration.name, []).append(
                json.loads((folder / "metrics.json").read_text())
            )
    return results


def _metric_names(table: TableSpec) -> list[str]:
    names = list(table.protocol["metrics"])
    if table.protocol.get("success") is not None:
        names.append("success_rate")
    return names


def summarize(
    table: TableSpec, results: dict[str, list[dict[str, Any]]], metrics: list[str] | None = None
) -> list[dict[str, Any]]:
    """Per configuration: label, seeds, ``{metric: (mean, std, n)}`` over the finite run values, and
    ``per_seed``, ``{seed: {metric: value or None}}`` of each finished run.

    ``metrics`` defaults to the table's protocol metrics (plus the success rate when it has one).
    """
    metrics = list(metrics or _metric_names(table))
    rows = []
    for configuration in table.configurations:
        runs = sorted(results.get(configuration.name, []), key=lambda r: int(r["seed"]))
        row: dict[str, Any] = {
            "name": configuration.name,
            "label": configuration.label,
            "seeds": [int(r["seed"]) for r in runs],
            "wall_time_s": float(sum(r.get("training", {}).get("wall_time_s") or 0.0 for r in runs)),
            "metrics": {},
            "per_seed": {
                int(r["seed"]): {m: _finite(r["test"]["mean"].get(m)) for m in metrics} for r in runs
            },
        }
        for metric in metrics:
            values = [r["test"]["mean"].get(metric) for r in runs]
            finite = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
            mean = float(finite.mean()) if finite.size else math.nan
            std = float(finite.std(ddof=1)) if finite.size > 1 else math.nan
            row["metrics"][metric] = (mean, std, int(finite.size))
        rows.append(row)
    return rows


def format_cell(mean: float, std: float, n: int) -> str:
    """``"1.23 ± 0.04"`` (4 significant digits for the mean, 2 for the std); one value alone; "—" for none.

    Example:
        >>> format_cell(2.0, 1.0, 3), format_cell(0.5, float("nan"), 1), format_cell(float("nan"), 0.0, 0)
        ('2 ± 1', '0.5', '—')
    """
    if n == 0 or not math.isfinite(mean):
        return "—"
    if n == 1 or not math.isfinite(std):
        return f"{mean:.4g}"
    return f"{mean:.4g} ± {std:.2g}"


def format_table(
    table: TableSpec, results: dict[str, list[dict[str, Any]]], metrics: list[str] | None = None
) -> str:
    """The Markdown table of a table's finished runs (see the module docstring); ``metrics`` as in
    :func:`summarize`."""
    metrics = list(metrics or _metric_names(table))
    header = ["Method", *[METRIC_LABELS[m] for m in metrics], "seeds", "wall time (min)"]
    lines = [
        "| " + " | ".join(header) + " |",
        "| --- | " + " | ".join("---:" for _ in header[1:]) + " |",
    ]
    for row in summarize(table, results, metrics):
        cells = [row["label"]]
        cells += [format_cell(*row["metrics"][m]) for m in metrics]
        cells.append(str(len(row["seeds"])) if row["seeds"] else "—")
        cells.append(f"{row['wall_time_s'] / 60:.1f}" if row["seeds"] else "—")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_per_seed_table(
    table: TableSpec, results: dict[str, list[dict[str, Any]]], metrics: list[str] | None = None
) -> str:
    """The Markdown table of every finished run's own values: one row per configuration and seed.

    Values have 4 significant digits ("—" where a run has none); configurations without a finished run
    are left out. ``metrics`` as in :func:`summarize`.

    Example:
        >>> from movo.experiments.spec import Configuration, TableSpec
        >>> table = TableSpec("t", "t", {}, {"metrics": ["ate"], "success": None}, {"seeds": [0, 1]},
        ...                   (Configuration("a", "A", "gated", "flow"),))
        >>> runs = [{"seed": s, "test": {"mean": {"ate": v}}} for s, v in ((1, 0.25), (0, None))]
        >>> print(format_per_seed_table(table, {"a": runs}))
        | Method | seed | ATE (m) |
        | --- | ---: | ---: |
        | A | 0 | — |
        | A | 1 | 0.25 |
    """
    metrics = list(metrics or _metric_names(table))
    header = ["Method", "seed", *[METRIC_LABELS[m] for m in metrics]]
    lines = [
        "| " + " | ".join(header) + " |",
        "| --- | " + " | ".join("---:" for _ in header[1:]) + " |",
    ]
    for row in summarize(table, results, metrics):
        for seed, values in row["per_seed"].items():
            cells = [row["label"], str(seed)]
            cells += ["—" if values[m] is None else f"{values[m]:.4g}" for m in metrics]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def data_version(folder: str | os.PathLike) -> str:
    """The data version a table's data folder records, as the tables print it.

    ``"render version <k>"`` (:data:`movo.data.RENDER_VERSION` when the data was rendered), or
    ``"unrecorded"`` for a folder prepared before the version was recorded (or not prepared at all).
    """
    try:
        version = recorded_render_version(folder)
    except FileNotFoundError:
        return "unrecorded (no prepared data)"
    return "unrecorded" if version is None else f"render version {version}"


def plot_representative(
    table: TableSpec,
    out: str | os.PathLike,
    max_methods: int = 6,
    subfolder: str | None = None,
    title: str | None = None,
) -> list[Path]:
    """Top-view plots (x-z) of each test sequence: ground truth and the lowest-seed run of each method.

    Files: ``<out>/plots/<sequence>.png``, written atomically. Methods without trajectories are left out.
    With ``subfolder`` (e.g. ``"real_kitti"``) the trajectories are read from ``<run>/<subfolder>/`` and
    the plots go to ``<out>/<subfolder>/plots/``; ``title`` replaces the table's title.
    """
    out = Path(out)
    chosen = {}
    for run in table.runs():
        base = run.folder(out) if subfolder is None else run.folder(out) / subfolder
        folder = base / "trajectories"
        if (
            run.configuration.name not in chosen
            and (run.folder(out) / "done.json").is_file()
            and folder.is_dir()
        ):
            chosen[run.configuration.name] = (run.configuration.label, folder)
    if not chosen:
        return []
    first = next(iter(chosen.values()))[1]
    paths = []
    for gt_file in sorted((first / "ground_truth").glob("*.txt")):
        sequence = gt_file.stem
        gt = read_trajectory(gt_file, format="kitti").poses
        estimates = {}
        for label, folder in list(chosen.values())[:max_methods]:
            path = folder / f"{sequence}.txt"
            if path.is_file():
                estimates[label] = read_trajectory(path, format="kitti").poses[:, :3, 3]
        figure = top_view_figure(
            gt[:, :3, 3], estimates, title=f"{title or table.title}: test sequence {sequence}"
        )
        target = (out if subfolder is None else out / subfolder) / "plots" / f"{sequence}.png"
        save_figure(figure, target)
        paths.append(target)
    return paths


def write_table(table: TableSpec, out: str | os.PathLike, plots: bool = True) -> str:
    """Aggregate a table's output folder: ``<out>/table.md`` and ``<out>/table.json``; returns the Markdown.

    The Markdown starts with the table's title and a line naming the benchmark and profile, then the table.
    """
    out = Path(out)
    results = collect_results(table, out)
    version = data_version(out / "data")
    benchmark = table.benchmark
    splits = benchmark["splits"]
    heading = f"### {table.title}" + (f" — profile `{table.profile}`" if table.profile else "")
    data_line = (
        f"{benchmark['scene']} scenes, {benchmark['image_size'][0]}x{benchmark['image_size'][1]}, pairs "
        f"(t, t+{benchmark['stride']}), {benchmark['sequence_length']} frames per sequence, sequences "
        f"train/val/test {splits['train']['num_sequences']}/{splits['val']['num_sequences']}/"
        f"{splits['test']['num_sequences']}, flow {benchmark['flow']['estimator']} "
        f"{benchmark['flow']['params'] or ''}, depth noise {benchmark['depth_noise']}·d², holes "
        f"{benchmark['depth_holes']}, moving objects {benchmark['moving_objects']}; training up to "
        f"{table.training['max_epochs']} epochs, batch {table.training['batch_size']}; loss "
        f"{table.protocol['loss']}; metrics: mean over the test sequences, mean ± std over seeds "
        f"(each seed's values below). Data version: {version}."
    )
    metadata_file = out / "data" / "metadata.json"
    if metadata_file.is_file():
        splits_info = json.loads(metadata_file.read_text()).get("splits", {})
        if "test" in splits_info:
            info = splits_info["test"]
            data_line += (
                f" Test split: {info['pairs']} pairs; flow error of the estimator against the exact flow "
                f"(pixels visible in both frames): median {info['flow_epe_median_px']:.3g} px, mean "
                f"{info['flow_epe_mean_px']:.3g} px."
            )
    markdown = "\n".join(
        [
            heading,
            "",
            data_line,
            "",
            format_table(table, results),
            "",
            "Per seed:",
            "",
            format_per_seed_table(table, results),
            "",
        ]
    )
    write_text_atomic(out / "table.md", markdown)
    rows = summarize(table, results)
    document = [
        {
            **{k: v for k, v in row.items() if k not in ("metrics", "per_seed")},
            "data_version": version,
            # NaN means and stds become null in json_safe below
            "metrics": {m: {"mean": a, "std": b, "n": n} for m, (a, b, n) in row["metrics"].items()},
            "per_seed": row["per_seed"],
        }
        for row in rows
    ]
    write_json_atomic(out / "table.json", json_safe(document))
    if plots:
        plot_representative(table, out)
    return markdown


def _finite(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None
