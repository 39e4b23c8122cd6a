"""The checks of an experiment table: every section's keys, types and ranges, and its defaults.

:func:`check_table` turns the mapping of a table YAML (profile and overrides applied) into checked plain
data with the defaults filled in; :func:`movo.experiments.spec.load_table` builds the
:class:`~movo.experiments.spec.TableSpec` from it. Every error names the file and the key.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["LEAST_SQUARES", "METRIC_LABELS", "TOP_KEYS", "check_table", "deep_merge"]

#: Column headers of the metrics a protocol may list (:func:`movo.metrics.sequence_metrics` names).
METRIC_LABELS: dict[str, str] = {
    "t_rel": "t_rel (%)",
    "r_rel": "r_rel (deg/100 m)",
    "t_rel_rmse": "t_rel RMSE (%)",
    "r_rel_rmse": "r_rel RMSE (deg/100 m)",
    "ate": "ATE (m)",
    "ate_sim3": "ATE Sim(3) (m)",
    "ate_none": "ATE unaligned (m)",
    "rpe_t": "RPE_t (m)",
    "rpe_r": "RPE_r (deg)",
    "success_rate": "success (%)",
}

_SPLITS = ("train", "val", "test")
#: the network name of the parameter-free least-squares solver (a configuration that is not trained).
LEAST_SQUARES = "least_squares"
#: the top-level keys of a table YAML.
TOP_KEYS = {
    "name",
    "title",
    "description",
    "benchmark",
    "protocol",
    "training",
    "configurations",
    "profiles",
}
_BENCHMARK_DEFAULTS: dict[str, Any] = {
    "scene": "indoor",
    "image_size": [90, 160],
    "stride": 1,
    "step": None,
    "sequence_length": 100,
    "splits": {},
    "depth_noise": 0.0,
    "depth_holes": 0.0,
    "moving_objects": 0,
    "brightness": 0.0,
    "white_balance": 0.0,
    "motion_blur": 0.0,
    "flow": {"estimator": "dis", "params": {}},
}
_PROTOCOL_DEFAULTS: dict[str, Any] = {
    "loss": "mae",
    "huber_delta": 1.0,
    "rotation_weight": 50.0,
    "translation_weight": 1.0,
    "metrics": ["ate", "rpe_t", "rpe_r"],
    "success": None,
}
_TRAINING_DEFAULTS: dict[str, Any] = {
    "seeds": [0, 1, 2],
    "max_epochs": 100,
    "max_steps": None,
    "max_time": None,
    "batch_size": 128,
    "eval_batch_size": None,
    "lr": 1e-3,
    "lr_factor": 0.5,
    "lr_patience": 10,
    "min_lr": 1e-5,
    "checkpoint_every_n_steps": None,
    "num_workers": 0,
}


def deep_merge(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``update`` merged in: nested mappings merge key by key, anything else replaces."""
    merged = copy.deepcopy(dict(base))
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def _fail(path: Path, key: str, message: str) -> ValueError:
    return ValueError(f"{path}: {key}: {message}")


def _section(table: Mapping[str, Any], name: str, defaults: Mapping[str, Any], path: Path) -> dict[str, Any]:
    given = table.get(name) or {}
    if not isinstance(given, Mapping):
        raise _fail(path, name, f"must be a mapping, got {type(given).__name__}")
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise _fail(path, name, f"unknown keys {unknown}; allowed: {sorted(defaults)}")
    return deep_merge(defaults, given)


def _int(path: Path, key: str, value: Any, low: int, allow_none: bool = False) -> int | None:
    if value is None and allow_none:
        return None
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise _fail(path, key, f"must be an integer >= {low}, got {value!r}")
    return value


def _number(path: Path, key: str, value: Any, low: float, high: float = float("inf")) -> float:
    if not isinstance(value, int | float) or isinstance(value, bool) or not low <= value <= high:
        raise _fail(path, key, f"must be a number in [{low}, {high}], got {value!r}")
    return float(value)


def check_table(table: Mapping[str, Any], path: Path) -> dict[str, Any]:
    """Check a table mapping (profiles applied, ``profiles`` removed) and fill in the defaults.

    Args:
        table: the table's mapping.
        path: the YAML file it came from, for the messages.

    Returns:
        ``name``, ``title``, ``description``, ``benchmark``, ``protocol``, ``training`` (checked, defaults
        filled in) and ``configurations``, a list of :class:`~movo.experiments.spec.Configuration`
        arguments.

    Raises:
        ValueError: a malformed entry; the message names the file and the key.
    """
    name = table.get("name")
    if not isinstance(name, str) or not name or any(c in name for c in "/\\ "):
        raise _fail(path, "name", f"must be a non-empty string without spaces or slashes, got {name!r}")
    benchmark = _section(table, "benchmark", _BENCHMARK_DEFAULTS, path)
    protocol = _section(table, "protocol", _PROTOCOL_DEFAULTS, path)
    training = _section(table, "training", _TRAINING_DEFAULTS, path)

    from movo.data.synthetic.sequences import SCENE_TYPES  # here: the module imports torch

    if benchmark["scene"] not in SCENE_TYPES:
        raise _fail(
            path, "benchmark.scene", f"must be one of {sorted(SCENE_TYPES)}, got {benchmark['scene']!r}"
        )
    size = benchmark["image_size"]
    if not isinstance(size, Sequence) or len(size) != 2 or any(not isinstance(s, int) or s < 8 for s in size):
        raise _fail(path, "benchmark.image_size", f"must be [H, W] with integers >= 8, got {size!r}")
    benchmark["image_size"] = [int(size[0]), int(size[1])]
    _int(path, "benchmark.stride", benchmark["stride"], 1)
    if benchmark["step"] is None:
        benchmark["step"] = benchmark["stride"]
    _int(path, "benchmark.step", benchmark["step"], 1)
    _int(path, "benchmark.sequence_length", benchmark["sequence_length"], benchmark["stride"] + 1)
    _number(path, "benchmark.depth_noise", benchmark["depth_noise"], 0.0)
    _number(path, "benchmark.depth_holes", benchmark["depth_holes"], 0.0, 0.99)
    _int(path, "benchmark.moving_objects", benchmark["moving_objects"], 0)
    _number(path, "benchmark.brightness", benchmark["brightness"], 0.0)
    _number(path, "benchmark.white_balance", benchmark["white_balance"], 0.0)
    _number(path, "benchmark.motion_blur", benchmark["motion_blur"], 0.0, 1.0)
    splits = benchmark["splits"]
    if not isinstance(splits, Mapping) or sorted(splits) != sorted(_SPLITS):
        raise _fail(path, "benchmark.splits", f"must have exactly the keys {list(_SPLITS)}, got {splits!r}")
    seeds_seen: dict[int, str] = {}
    for split in _SPLITS:
        entry = splits[split]
        key = f"benchmark.splits.{split}"
        if not isinstance(entry, Mapping) or sorted(entry) != ["num_sequences", "seed"]:
            raise _fail(path, key, f"must be {{seed: int, num_sequences: int}}, got {entry!r}")
        seed = _int(path, f"{key}.seed", entry["seed"], 0)
        _int(path, f"{key}.num_sequences", entry["num_sequences"], 1)
        if seed in seeds_seen:
            raise _fail(
                path, f"{key}.seed", f"{seed} is also the seed of {seeds_seen[seed]}: splits must differ"
            )
        seeds_seen[seed] = split
    flow = benchmark["flow"]
    if not isinstance(flow, Mapping) or not isinstance(flow.get("estimator"), str):
        raise _fail(path, "benchmark.flow", f"must be {{estimator: name, params: {{...}}}}, got {flow!r}")
    unknown = sorted(set(flow) - {"estimator", "params"})
    if unknown:
        raise _fail(path, "benchmark.flow", f"unknown keys {unknown}")
    # movo.data and movo.nn import torch: imported on use, so that reading a table (and `movo experiment
    # --help`) stays light.
    from movo.data import build_flow_estimator

    try:
        build_flow_estimator(flow["estimator"], **dict(flow.get("params") or {}))
    except (ValueError, TypeError, ImportError) as error:
        raise _fail(path, "benchmark.flow", str(error)) from error
    benchmark["flow"] = {"estimator": flow["estimator"], "params": dict(flow.get("params") or {})}

    from movo.nn import LOSS_KINDS  # torch: see build_flow_estimator above

    if protocol["loss"] not in LOSS_KINDS:
        raise _fail(path, "protocol.loss", f"must be one of {list(LOSS_KINDS)}, got {protocol['loss']!r}")
    metrics = protocol["metrics"]
    if not isinstance(metrics, Sequence) or isinstance(metrics, str) or not metrics:
        raise _fail(path, "protocol.metrics", f"must be a non-empty list, got {metrics!r}")
    bad = [m for m in metrics if m not in METRIC_LABELS or m == "success_rate"]
    if bad:
        raise _fail(path, "protocol.metrics", f"unknown metrics {bad}; known: {sorted(METRIC_LABELS)}")
    protocol["metrics"] = list(metrics)
    success = protocol["success"]
    if success is not None:
        if not isinstance(success, Mapping) or sorted(success) != ["max_ate_fraction"]:
            raise _fail(path, "protocol.success", f"must be {{max_ate_fraction: number}}, got {success!r}")
        _number(path, "protocol.success.max_ate_fraction", success["max_ate_fraction"], 0.0)
    for key in ("huber_delta", "rotation_weight", "translation_weight"):
        _number(path, f"protocol.{key}", protocol[key], 0.0)

    seeds = training["seeds"]
    if not isinstance(seeds, Sequence) or not seeds or any(not isinstance(s, int) or s < 0 for s in seeds):
        raise _fail(
            path, "training.seeds", f"must be a non-empty list of non-negative integers, got {seeds!r}"
        )
    if len(set(seeds)) != len(seeds):
        raise _fail(path, "training.seeds", f"repeats a seed: {seeds!r}")
    training["seeds"] = [int(s) for s in seeds]
    _int(path, "training.max_epochs", training["max_epochs"], 1)
    _int(path, "training.max_steps", training["max_steps"], 1, allow_none=True)
    if training["max_time"] is not None and not isinstance(training["max_time"], str):
        raise _fail(path, "training.max_time", f"must be 'DD:HH:MM:SS' or null, got {training['max_time']!r}")
    _int(path, "training.batch_size", training["batch_size"], 1)
    _int(path, "training.eval_batch_size", training["eval_batch_size"], 1, allow_none=True)
    _number(path, "training.lr", training["lr"], 1e-12)
    _number(path, "training.lr_factor", training["lr_factor"], 1e-6, 1.0)
    _int(path, "training.lr_patience", training["lr_patience"], 0)
    _number(path, "training.min_lr", training["min_lr"], 0.0)
    _int(path, "training.checkpoint_every_n_steps", training["checkpoint_every_n_steps"], 1, allow_none=True)
    _int(path, "training.num_workers", training["num_workers"], 0)

    configurations = _check_configurations(table.get("configurations"), path)
    return {
        "name": name,
        "title": str(table.get("title") or name),
        "description": str(table.get("description") or ""),
        "benchmark": benchmark,
        "protocol": protocol,
        "training": training,
        "configurations": configurations,
    }


def _check_configurations(entries: Any, path: Path) -> list[dict[str, Any]]:
    from movo.nn import NETWORKS, REPRESENTATIONS  # torch: imported on use, as in check_table

    if not isinstance(entries, Sequence) or isinstance(entries, str) or not entries:
        raise _fail(path, "configurations", "must be a non-empty list")
    allowed = {"name", "label", "network", "input", "network_kwargs", "input_kwargs", "seeds"}
    networks = sorted({*NETWORKS, LEAST_SQUARES})
    result = []
    names: set[str] = set()
    for index, entry in enumerate(entries):
        key = f"configurations[{index}]"
        if not isinstance(entry, Mapping):
            raise _fail(path, key, f"must be a mapping, got {entry!r}")
        unknown = sorted(set(entry) - allowed)
        if unknown:
            raise _fail(path, key, f"unknown keys {unknown}; allowed: {sorted(allowed)}")
        name = entry.get("name")
        if not isinstance(name, str) or not name or any(c in name for c in "/\\ *?[]"):
            raise _fail(path, f"{key}.name", f"must be a plain identifier, got {name!r}")
        if name in names:
            raise _fail(path, f"{key}.name", f"{name!r} appears twice")
        names.add(name)
        network = entry.get("network")
        if network not in networks:
            raise _fail(path, f"{key}.network", f"unknown network {network!r}; available: {networks}")
        representation = entry.get("input")
        if network != LEAST_SQUARES and representation not in REPRESENTATIONS:
            raise _fail(
                path,
                f"{key}.input",
                f"unknown input {representation!r}; available: {sorted(REPRESENTATIONS)}",
            )
        for kw in ("network_kwargs", "input_kwargs"):
            if not isinstance(entry.get(kw) or {}, Mapping):
                raise _fail(path, f"{key}.{kw}", "must be a mapping")
        seeds = entry.get("seeds") or ()
        if not isinstance(seeds, Sequence) or any(not isinstance(s, int) or s < 0 for s in seeds):
            raise _fail(path, f"{key}.seeds", f"must be a list of non-negative integers, got {seeds!r}")
        result.append(
            {
                "name": name,
                "label": str(entry.get("label") or name),
                "network": network,
                "input": None if network == LEAST_SQUARES else representation,
                "network_kwargs": dict(entry.get("network_kwargs") or {}),
                "input_kwargs": dict(entry.get("input_kwargs") or {}),
                "seeds": tuple(int(s) for s in seeds),
            }
        )
    return result
