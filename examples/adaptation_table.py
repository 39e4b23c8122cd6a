"""The tables of docs/adaptation.md from the output folders of ``examples/adaptation_study.py``.

    python examples/adaptation_table.py runs/adaptation/tum_mm

prints, per route, the seeds, mean ± sample std of ATE, RPE_t and RPE_r on the test pairs, the change
against the synthetic-only model each run started from (the mean over seeds of the run's ratio to the
synthetic row of its checkpoint seed; the least-squares row: to the synthetic row's mean) and the summed
wall time; then every seed's values.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ROUTES = {
    "synthetic": "synthetic only (table checkpoint)",
    "photometric": "photometric adaptation",
    "synthesized": "synthesized pairs",
    "both": "synthesized pairs, then photometric",
    "least_squares": "least squares (no training)",
    "hybrid": "hybrid (table checkpoint + solver)",
}
METRICS = ("ate", "rpe_t", "rpe_r")


def _records(out: Path) -> dict[str, list[dict]]:
    rows: dict[str, list[dict]] = {}
    for path in sorted(out.glob("*_seed*.json")):
        record = json.loads(path.read_text())
        rows.setdefault(record["route"], []).append(record)
    for records in rows.values():
        records.sort(key=lambda r: r["seed"])
    return rows


def _checkpoint_seed(record: dict) -> int:
    value = record.get("checkpoint_seed")
    return record["seed"] if value is None else int(value)


def _cell(values: list[float], digits: int) -> str:
    if len(values) == 1:
        return f"{values[0]:.{digits}f}"
    return f"{np.mean(values):.{digits}f} ± {np.std(values, ddof=1):.{digits}f}"


def _change(records: list[dict], synthetic: dict[int, dict], key: str, route: str) -> str:
    if not synthetic or route == "synthetic":
        return ""
    if route == "least_squares":
        reference = np.mean([r["test"][key] for r in synthetic.values()])
        ratios = [r["test"][key] / reference for r in records]
    else:
        ratios = [r["test"][key] / synthetic[_checkpoint_seed(r)]["test"][key] for r in records]
    return f"{100 * (np.mean(ratios) - 1):+.0f} %"


def table(out: Path) -> str:
    """The Markdown of one output folder: the summary table and the per-seed values."""
    rows = _records(out)
    synthetic = {_checkpoint_seed(r): r for r in rows.get("synthetic", [])}
    lines = [
        "| route | seeds | ATE (m) | RPE_t (m) | RPE_r (deg) | RPE_t / RPE_r vs synthetic "
        "| compute (s, all seeds) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    per_seed = [
        "| route | seed (checkpoint) | ATE (m) | RPE_t (m) | RPE_r (deg) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for route, label in ROUTES.items():
        records = rows.get(route)
        if not records:
            continue
        cells = [_cell([r["test"][k] for r in records], 2 if k == "rpe_r" else 4) for k in METRICS]
        change = ""
        if route != "synthetic" and synthetic:
            change = " / ".join(_change(records, synthetic, key, route) for key in ("rpe_t", "rpe_r"))
        wall = sum(r.get("wall_time_s", 0.0) for r in records)
        seeds = ",".join(str(r["seed"]) for r in records)
        lines.append(f"| {label} | {seeds} | {' | '.join(cells)} | {change} | {wall:.0f} |")
        for r in records:
            values = " | ".join(f"{r['test'][k]:.{2 if k == 'rpe_r' else 4}f}" for k in METRICS)
            per_seed.append(f"| {label} | {r['seed']} ({_checkpoint_seed(r)}) | {values} |")
    return "\n".join(lines) + "\n\nPer seed:\n\n" + "\n".join(per_seed)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="+", type=Path, help="output folders of examples/adaptation_study.py")
    args = parser.parse_args(argv)
    for out in args.out:
        if len(args.out) > 1:
            print(f"### {out}\n")
        print(table(out))
        print()


if __name__ == "__main__":
    main()
