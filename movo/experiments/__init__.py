"""The paper's experiments as tables: definitions, resumable runs, aggregation (``movo experiment``).

See ``examples/experiments/*.yaml`` for the tables and docs/RESULTS.md for what they found.
"""

from movo._lazy import lazy_exports

#: module -> its public names; each is imported on first use (PEP 562), so that ``movo experiment --help``
#: and ``import movo.experiments.spec`` do not import Lightning and torch.
_MODULES: dict[str, list[str]] = {
    "movo.experiments.aggregate": [
        "collect_results",
        "data_version",
        "format_per_seed_table",
        "format_table",
        "summarize",
        "write_table",
    ],
    "movo.experiments.data": [
        "PackedDataset",
        "prepare_benchmark",
        "realistic_valid",
        "recorded_render_version",
    ],
    "movo.experiments.real": ["evaluate_real", "prepare_real"],
    "movo.experiments.runner": [
        "ExperimentDataModule",
        "build_task",
        "path_length",
        "run_single",
        "run_status",
        "run_table",
    ],
    "movo.experiments.spec": ["Configuration", "RunSpec", "TableSpec", "load_table"],
}
_EXPORTS: dict[str, str] = {name: module for module, names in _MODULES.items() for name in names}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())

__all__ = sorted(_EXPORTS)
