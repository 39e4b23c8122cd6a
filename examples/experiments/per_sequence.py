"""Per test sequence: one metric of every method (mean over its finished seeds), with the path lengths.

The tables of ``movo experiment table`` average over the test sequences; this prints the sequences one by
one, plus the worst and the median sequence of each method (robustness shows in the worst case) and, per
sequence, the method that did best. Markdown, from the runs' ``metrics.json`` files only.

Usage::

    python examples/experiments/per_sequence.py examples/experiments/indoor.yaml --profile medium \\
        --out runs/experiments/indoor_medium --metric ate
    python examples/experiments/per_sequence.py ... --real kitti   # the runs' real-data numbers
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from movo.experiments import load_table


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("table")
    parser.add_argument("--profile")
    parser.add_argument("--out", required=True)
    parser.add_argument("--metric", default="ate")
    parser.add_argument("--real", help="read <run>/real_<name>/metrics.json instead")
    args = parser.parse_args(argv)
    table = load_table(args.table, profile=args.profile)
    name = "metrics.json" if args.real is None else f"real_{args.real}/metrics.json"
    rows: dict[str, dict[str, list[float]]] = {}
    lengths: dict[str, float] = {}
    for run in table.runs():
        path = run.folder(args.out) / name
        if not (run.folder(args.out) / "done.json").is_file() or not path.is_file():
            continue
        test = json.loads(path.read_text())["test"]
        lengths.update(test["path_length_m"])
        for sequence, values in test["sequences"].items():
            value = values.get(args.metric)
            value = math.nan if value is None else float(value)
            rows.setdefault(run.configuration.label, {}).setdefault(sequence, []).append(value)
    if not rows:
        raise SystemExit(f"no finished runs with {name} in {args.out}")
    sequences = sorted(lengths)
    means = {
        label: [float(np.nanmean(cells[s])) if s in cells else math.nan for s in sequences]
        for label, cells in rows.items()
    }
    best = {
        s: min(means, key=lambda m, i=i: math.inf if math.isnan(means[m][i]) else means[m][i])
        for i, s in enumerate(sequences)
    }
    header = ["Method", *sequences, "median", "worst"]
    print(f"{args.metric} per test sequence (mean over seeds); **bold**: best method of the sequence")
    print()
    print("| " + " | ".join(header) + " |")
    print("| --- | " + " | ".join("---:" for _ in header[1:]) + " |")
    print("| path length (m) | " + " | ".join(f"{lengths[s]:.3g}" for s in sequences) + " | | |")
    for label, values in means.items():
        cells = [
            (f"**{v:.3g}**" if best[s] == label else f"{v:.3g}") if math.isfinite(v) else "—"
            for s, v in zip(sequences, values, strict=True)
        ]
        finite = [v for v in values if math.isfinite(v)]
        cells += [f"{np.median(finite):.3g}", f"{max(finite):.3g}"] if finite else ["—", "—"]
        print(f"| {label} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
