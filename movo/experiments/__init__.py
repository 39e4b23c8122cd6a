"""The paper's experiments as tables: definitions, resumable runs, aggregation (``movo experiment``).

See ``examples/experiments/*.yaml`` for the tables and docs/RESULTS.md for what they found.
"""

from movo.experiments.aggregate import collect_results, format_cell, format_table, summarize, write_table
from movo.experiments.data import PackedDataset, prepare_benchmark, realistic_valid
from movo.experiments.real import evaluate_real, prepare_real
from movo.experiments.runner import (
    ExperimentDataModule,
    build_task,
    path_length,
    run_single,
    run_status,
    run_table,
    success_rate,
)
from movo.experiments.spec import Configuration, RunSpec, TableSpec, load_table

__all__ = [
    "Configuration",
    "ExperimentDataModule",
    "PackedDataset",
    "RunSpec",
    "TableSpec",
    "build_task",
    "collect_results",
    "evaluate_real",
    "format_cell",
    "format_table",
    "load_table",
    "path_length",
    "prepare_benchmark",
    "prepare_real",
    "realistic_valid",
    "run_single",
    "run_status",
    "run_table",
    "success_rate",
    "summarize",
    "write_table",
]
