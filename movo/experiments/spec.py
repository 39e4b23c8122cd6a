"""Experiment tables as data: what a table YAML holds, how profiles and overrides apply, which runs it makes.

A table (``examples/experiments/*.yaml``) names a benchmark (synthetic scene, image size, pair sampling,
fixed train / val / test sequence seeds, depth noise and holes, moving objects, the flow estimator run on
the rendered images), a protocol (loss, metrics, success criterion), a training schedule with its seeds,
and the list of configurations (network x input representation, or the parameter-free least-squares
solver). :func:`load_table` reads it and checks it (:mod:`movo.experiments.validation`);
:meth:`TableSpec.runs` expands it into one :class:`RunSpec` per (configuration, seed).
"""

from __future__ import annotations

import copy
import fnmatch
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from movo.experiments.validation import LEAST_SQUARES, METRIC_LABELS, TOP_KEYS, check_table, deep_merge

__all__ = [
    "METRIC_LABELS",
    "Configuration",
    "RunSpec",
    "TableSpec",
    "apply_overrides",
    "deep_merge",
    "load_table",
    "parse_override",
]


@dataclass(frozen=True)
class Configuration:
    """One row of a table: a pose network on an input representation (or the least-squares solver).

    Attributes:
        name: identifier, used in run folder names and ``--only`` patterns.
        label: the row label of the Markdown table.
        network: ``movo.nn`` network name ("gated", "plain", "lsvo", "3dflow", "rtn") or "least_squares".
        input: representation name ("flow", "flow_disparity", "motion_maps", "motion_maps_4", "rgbd",
            "flow_depth_flow"); ignored by "least_squares", which reads flow and depth itself.
        network_kwargs: extra arguments of the network.
        input_kwargs: extra arguments of the representation.
        seeds: seeds of this configuration (default: the table's).
    """

    name: str
    label: str
    network: str
    input: str | None
    network_kwargs: Mapping[str, Any] = field(default_factory=dict)
    input_kwargs: Mapping[str, Any] = field(default_factory=dict)
    seeds: tuple[int, ...] = ()

    @property
    def trainable(self) -> bool:
        """Whether the configuration is trained (everything but the least-squares solver)."""
        return self.network != LEAST_SQUARES

    def as_dict(self, seeds: bool = True) -> dict[str, Any]:
        """The configuration as plain data, as in a table YAML (without ``seeds`` if told so)."""
        entry = {
            "name": self.name,
            "label": self.label,
            "network": self.network,
            "input": self.input,
            "network_kwargs": dict(self.network_kwargs),
            "input_kwargs": dict(self.input_kwargs),
        }
        return {**entry, "seeds": list(self.seeds)} if seeds else entry


@dataclass(frozen=True)
class RunSpec:
    """One run: a configuration with one seed, in the folder ``<out>/<configuration>/seed<k>``."""

    table: TableSpec
    configuration: Configuration
    seed: int

    @property
    def run_id(self) -> str:
        return f"{self.configuration.name}/seed{self.seed}"

    def folder(self, out: str | os.PathLike) -> Path:
        return Path(out) / self.configuration.name / f"seed{self.seed}"

    def settings(self) -> dict[str, Any]:
        """Everything that determines the run's result (written to its ``config.yaml``)."""
        return {
            "table": self.table.name,
            "configuration": self.configuration.as_dict(seeds=False),
            "seed": self.seed,
            "benchmark": copy.deepcopy(self.table.benchmark),
            "protocol": copy.deepcopy(self.table.protocol),
            "training": {k: v for k, v in self.table.training.items() if k != "seeds"},
        }


@dataclass(frozen=True)
class TableSpec:
    """A checked experiment table (see the module docstring and ``examples/experiments``).

    Attributes:
        name: table name (default output folder ``runs/experiments/<name>``).
        title: heading of the Markdown table.
        benchmark: data settings, defaults filled in.
        protocol: loss, metrics, success criterion.
        training: schedule and seeds.
        configurations: the table's rows, in order.
        source: the YAML file it came from.
        profile: the profile applied (``"smoke"``, ...) or ``None``.
    """

    name: str
    title: str
    benchmark: dict[str, Any]
    protocol: dict[str, Any]
    training: dict[str, Any]
    configurations: tuple[Configuration, ...]
    source: str = ""
    profile: str | None = None
    description: str = ""

    def configuration(self, name: str) -> Configuration:
        for configuration in self.configurations:
            if configuration.name == name:
                return configuration
        raise KeyError(f"table {self.name!r} has no configuration {name!r}")

    def runs(self, only: Sequence[str] | None = None) -> list[RunSpec]:
        """The runs of the table, configurations in order, seeds ascending.

        Args:
            only: shell patterns matched against configuration names and run ids
                (``"gated_*"``, ``"least_squares"``, ``"gated_flow/seed1"``); ``None`` keeps every run.

        Raises:
            ValueError: a pattern matches no run.
        """
        runs = []
        for configuration in self.configurations:
            seeds = configuration.seeds or tuple(self.training["seeds"])
            if not configuration.trainable:
                seeds = seeds[:1]  # deterministic: one run says everything
            runs.extend(RunSpec(self, configuration, int(seed)) for seed in seeds)
        if only is None:
            return runs
        unmatched = [p for p in only if not any(_matches(p, run) for run in runs)]
        if unmatched:
            names = ", ".join(c.name for c in self.configurations)
            raise ValueError(
                f"--only {unmatched}: no run of table {self.name!r} matches (configurations: {names})"
            )
        return [run for run in runs if any(_matches(p, run) for p in only)]

    def default_out(self) -> Path:
        suffix = f"_{self.profile}" if self.profile else ""
        return Path("runs") / "experiments" / f"{self.name}{suffix}"

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "title": self.title,
            "profile": self.profile,
            "benchmark": copy.deepcopy(self.benchmark),
            "protocol": copy.deepcopy(self.protocol),
            "training": copy.deepcopy(self.training),
            "configurations": [c.as_dict() for c in self.configurations],
        }


def _matches(pattern: str, run: RunSpec) -> bool:
    return fnmatch.fnmatchcase(run.configuration.name, pattern) or fnmatch.fnmatchcase(run.run_id, pattern)


def parse_override(text: str) -> dict[str, Any]:
    """``"training.max_epochs=5"`` -> ``{"training": {"max_epochs": 5}}`` (the value is read as YAML)."""
    if "=" not in text:
        raise ValueError(f"--set expects KEY.PATH=VALUE, got {text!r}")
    key, value = text.split("=", 1)
    parts = [p for p in key.strip().split(".") if p]
    if not parts:
        raise ValueError(f"--set expects KEY.PATH=VALUE, got {text!r}")
    nested: dict[str, Any] = {parts[-1]: yaml.safe_load(value)}
    for part in reversed(parts[:-1]):
        nested = {part: nested}
    return nested


def apply_overrides(raw: Mapping[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Apply ``--set`` overrides to a raw table mapping."""
    result = dict(raw)
    for text in overrides:
        result = deep_merge(result, parse_override(text))
    return result


def load_table(
    path: str | os.PathLike, profile: str | None = None, overrides: Sequence[str] = ()
) -> TableSpec:
    """Read and check a table YAML.

    Args:
        path: the YAML file.
        profile: name of an entry of its ``profiles`` mapping (e.g. ``"smoke"``), deep-merged over the
            table before checking.
        overrides: ``KEY.PATH=VALUE`` strings applied last (``training.max_epochs=5``).

    Returns:
        The checked :class:`TableSpec`.

    Raises:
        FileNotFoundError: no such file.
        ValueError: a malformed entry; the message names the file and the key.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"experiment table not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise ValueError(f"{path}: not valid YAML ({error})") from error
    if not isinstance(raw, Mapping):
        raise ValueError(f"{path}: an experiment table must be a mapping, got {type(raw).__name__}")
    unknown = sorted(set(raw) - TOP_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown top-level keys {unknown}; allowed: {sorted(TOP_KEYS)}")
    profiles = raw.get("profiles") or {}
    if not isinstance(profiles, Mapping):
        raise ValueError(f"{path}: 'profiles' must be a mapping of name -> overrides")
    table = {k: v for k, v in raw.items() if k != "profiles"}
    if profile is not None:
        if profile not in profiles:
            raise ValueError(f"{path}: no profile {profile!r} (profiles: {sorted(profiles)})")
        table = deep_merge(table, profiles[profile])
    table = apply_overrides(table, overrides)
    checked = check_table(table, path)
    configurations = tuple(Configuration(**entry) for entry in checked.pop("configurations"))
    return TableSpec(**checked, configurations=configurations, source=str(path), profile=profile)
