"""Tables of finished runs: mean ± std over seeds per configuration, in Markdown, in the paper's layout.

One row per configuration (the table's order: the paper's network on each input, the plain-convolution
ablation, the baselines, the classical solver), one column per protocol metric (the mean over the test
sequences of a run), each cell ``mean ± std`` over the finished seeds (sample standard deviation, ``n - 1``;
a single seed shows its value alone), plus the number of seeds and the wall time. Runs not finished show
"—". Numbers come only from the runs' ``metrics.json`` files.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from movo._atomic import atomic_path, write_text_atomic
from movo.experiments.data import write_json_atomic
from movo.experiments.spec import METRIC_LABELS, TableSpec

__all__ = [
    "collect_results",
    "format_cell",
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
    """Per configuration: label, seeds, and ``{metric: (mean, std, n)}`` over the finite run values.

    ``metrics`` defaults to the table's protocol metrics (plus the success rate when it has one).
    """
    rows = []
    for configuration in table.configurations:
        runs = results.get(configuration.name, [])
        row: dict[str, Any] = {
            "name": configuration.name,
            "label": configuration.label,
            "seeds": sorted(int(r["seed"]) for r in runs),
            "wall_time_s": float(sum(r.get("training", {}).get("wall_time_s") or 0.0 for r in runs)),
            "metrics": {},
        }
        for metric in metrics or _metric_names(table):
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
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from movo.metrics import read_trajectory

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
        # The object API on an Agg canvas: no pyplot state, the user's backend is left as it is.
        figure = Figure(figsize=(6, 6), dpi=100)
        FigureCanvasAgg(figure)
        axis = figure.add_subplot()
        gt = read_trajectory(gt_file, format="kitti").poses
        axis.plot(gt[:, 0, 3], gt[:, 2, 3], "k-", linewidth=2.5, label="ground truth")
        for label, folder in list(chosen.values())[:max_methods]:
            path = folder / f"{sequence}.txt"
            if path.is_file():
                pred = read_trajectory(path, format="kitti").poses
                axis.plot(pred[:, 0, 3], pred[:, 2, 3], "-", linewidth=1.2, label=label)
        axis.set_xlabel("x (m)")
        axis.set_ylabel("z (m)")
        axis.set_aspect("equal", adjustable="datalim")
        axis.grid(True, alpha=0.3)
        axis.legend(loc="best", fontsize=7)
        axis.set_title(f"{title or table.title}: test sequence {sequence}", fontsize=9)
        figure.tight_layout()
        target = (out if subfolder is None else out / subfolder) / "plots" / f"{sequence}.png"
        with atomic_path(target, suffix=".png") as tmp:
            figure.savefig(tmp, format="png")
        paths.append(target)
    return paths


def write_table(table: TableSpec, out: str | os.PathLike, plots: bool = True) -> str:
    """Aggregate a table's output folder: ``<out>/table.md`` and ``<out>/table.json``; returns the Markdown.

    The Markdown starts with the table's title and a line naming the benchmark and profile, then the table.
    """
    out = Path(out)
    results = collect_results(table, out)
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
        f"{table.protocol['loss']}; metrics: mean over the test sequences, mean ± std over seeds."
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
    markdown = "\n".join([heading, "", data_line, "", format_table(table, results), ""])
    write_text_atomic(out / "table.md", markdown)
    rows = summarize(table, results)
    write_json_atomic(
        out / "table.json",
        [
            {
                **{k: v for k, v in row.items() if k != "metrics"},
                "metrics": {
                    m: {"mean": _finite(a), "std": _finite(b), "n": n}
                    for m, (a, b, n) in row["metrics"].items()
                },
            }
            for row in rows
        ],
    )
    if plots:
        plot_representative(table, out)
    return markdown


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None
