"""The paper's experiments as tables: definitions, resumable runs, aggregation (``movo experiment``).

See ``examples/experiments/*.yaml`` for the tables and docs/RESULTS.md for what they found.
"""

from movo._lazy import lazy_exports

#: public name -> the module defining it; imported on first use (PEP 562), so that ``movo experiment
#: --help`` and ``import movo.experiments.spec`` do not import Lightning and torch.
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(
        ["collect_results", "format_cell", "format_table", "summarize", "write_table"],
        "movo.experiments.aggregate",
    ),
    **dict.fromkeys(["PackedDataset", "prepare_benchmark", "realistic_valid"], "movo.experiments.data"),
    **dict.fromkeys(["evaluate_real", "prepare_real"], "movo.experiments.real"),
    **dict.fromkeys(
        [
            "ExperimentDataModule",
            "build_task",
            "path_length",
            "run_single",
            "run_status",
            "run_table",
            "success_rate",
        ],
        "movo.experiments.runner",
    ),
    **dict.fromkeys(["Configuration", "RunSpec", "TableSpec", "load_table"], "movo.experiments.spec"),
}


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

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
