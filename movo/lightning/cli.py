"""``movo fit|validate|test|predict``: Lightning's CLI over :class:`VisualOdometryTask` and the data modules.

Model and data are chosen in subclass mode (``model.class_path`` / ``data.class_path`` in the YAML, or
``--model VisualOdometryTask --data SyntheticDataModule``); the data module defaults to
:class:`~movo.lightning.datamodule.SyntheticDataModule`. Four callbacks are always present and configured
under their own keys: ``trajectory_metrics``, ``trajectory_plots``, ``prediction_writer`` and
``stop_on_low_lr`` (e.g. ``--stop_on_low_lr.min_lr 1e-6``).

``--ckpt_path last`` means the newest ``last.ckpt`` of the configured run, across its ``version_N`` folders
(Lightning alone would look only in the new run's empty ``version_N`` and silently start from scratch):
``movo fit`` resumes it and logs into the same ``version_N`` folder; without such a checkpoint the command
stops with an error naming the checkpoints there are.

``model.input_size`` follows ``data.image_size`` (a link: configs give the size once, under ``data``). With
``data.image_size: null`` (the source's own size) the network keeps ``model.input_size`` (the task's
default 96 x 320 unless the config sets it) and the representation resizes the batches to it. Setting
``model.input_size`` to another size than a given ``data.image_size`` is an error, not silently overridden.
"""

from __future__ import annotations

import os
import re
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.cli import LightningArgumentParser, LightningCLI
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger
from lightning.pytorch.utilities import rank_zero_only

from movo.lightning.callbacks import PredictionWriter, StopOnLowLR, TrajectoryMetrics, TrajectoryPlots
from movo.lightning.datamodule import VODataModule
from movo.lightning.datamodule_base import DataConfigError
from movo.lightning.task import VisualOdometryTask
from movo.nn.regressor import DEFAULT_INPUT_SIZE

__all__ = ["MovoCLI", "find_last_checkpoint", "lightning_main", "network_input_size", "user_error"]

_VERSION = re.compile(r"version_(\d+)")
_LAST = re.compile(rf"^{ModelCheckpoint.CHECKPOINT_NAME_LAST}(-v?\d+)?$")


def network_input_size(
    image_size: Sequence[int] | None, input_size: Sequence[int] | None
) -> tuple[int, int] | None:
    """The ``model.input_size`` the CLI gives the task: the data module's ``image_size`` when it has one.

    **Convention:** ``image_size`` ``None`` (the source's own size) keeps ``input_size`` (the config's, or
    the task's default), which the representation resizes the batches to. An ``input_size`` other than the
    task's default that differs from a given ``image_size`` is a contradiction in the configuration.

    Args:
        image_size: ``data.image_size``, (H, W) or ``None``.
        input_size: ``model.input_size`` as parsed so far, (H, W).

    Returns:
        The (H, W) of the network input (``input_size`` unchanged when ``image_size`` is ``None``).

    Raises:
        ValueError: ``input_size`` was set to a size other than ``image_size``.

    Example:
        >>> network_input_size((48, 80), (96, 320))  # the task's default follows the data
        (48, 80)
        >>> network_input_size(None, (96, 320))
        (96, 320)
    """
    if image_size is None:
        return None if input_size is None else tuple(input_size)
    image_size = tuple(image_size)
    if input_size is not None and tuple(input_size) not in (DEFAULT_INPUT_SIZE, image_size):
        raise ValueError(
            f"model.input_size={list(input_size)} (from the config, the command line or the --ckpt_path "
            f"checkpoint) contradicts data.image_size={list(image_size)}: the CLI sets model.input_size from "
            f"data.image_size; leave model.input_size out, give data.image_size={list(input_size)}, or set "
            "data.image_size to null (the source's size, resized to model.input_size by the representation)"
        )
    return image_size


def _last_in(folder: Path) -> Path | None:
    """The most recently written ``last*.ckpt`` of a checkpoint folder (as Lightning chooses among them)."""
    found = [p for p in folder.glob("*.ckpt") if _LAST.match(p.stem)] if folder.is_dir() else []
    return max(found, key=lambda p: p.stat().st_mtime) if found else None


def find_last_checkpoint(root: str | os.PathLike) -> tuple[Path, str]:
    """The newest ``<root>/version_N/checkpoints/last.ckpt`` (highest N that has one) and its ``version_N``.

    Args:
        root: a logger's run folder, e.g. ``<default_root_dir>/lightning_logs``.

    Returns:
        The checkpoint and the name of its version folder.

    Raises:
        FileNotFoundError: no ``version_N`` has a ``last.ckpt``; the message names the checkpoints there
            are (to pass as ``--ckpt_path``) or says that there are none.

    Example:
        >>> import tempfile
        >>> root = Path(tempfile.mkdtemp())
        >>> for n in (0, 2, 10):
        ...     (root / f"version_{n}" / "checkpoints").mkdir(parents=True)
        ...     (root / f"version_{n}" / "checkpoints" / "last.ckpt").touch()
        >>> path, version = find_last_checkpoint(root)
        >>> version, path.relative_to(root).as_posix()
        ('version_10', 'version_10/checkpoints/last.ckpt')
    """
    root = Path(root)
    versions = sorted(
        (int(m.group(1)), p)
        for p in (root.iterdir() if root.is_dir() else ())
        if (m := _VERSION.fullmatch(p.name))
    )
    for _, folder in reversed(versions):
        last = _last_in(folder / "checkpoints")
        if last is not None:
            return last, folder.name
    others = sorted(root.glob("version_*/checkpoints/*.ckpt"), key=lambda p: p.stat().st_mtime)
    hint = (
        f"the newest checkpoint there is {others[-1]} (pass it as --ckpt_path {others[-1]}; save a last.ckpt "
        "with a ModelCheckpoint callback with save_last: true)"
        if others
        else "there is no checkpoint there at all (leave out --ckpt_path to train from scratch)"
    )
    raise FileNotFoundError(f"--ckpt_path last: no version_N/checkpoints/last.ckpt under {root}; {hint}")


class MovoCLI(LightningCLI):
    """``LightningCLI`` with movo's callbacks and defaults (synthetic data, seed 0, configs overwritten).

    ``model.input_size`` is linked to ``data.image_size`` (:func:`network_input_size`).

    ``--ckpt_path last`` is resolved to the run's newest ``last.ckpt`` before the subcommand runs (see the
    module docstring); ``fit`` then logs into that checkpoint's ``version_N`` folder.
    """

    def add_arguments_to_parser(self, parser: LightningArgumentParser) -> None:
        # The link reads its own target too, to see a model.input_size that the config set (the link would
        # otherwise overwrite it without a word).
        parser.link_arguments(
            ("data.init_args.image_size", "model.init_args.input_size"),
            "model.init_args.input_size",
            compute_fn=network_input_size,
        )
        parser.add_lightning_class_args(TrajectoryMetrics, "trajectory_metrics")
        parser.add_lightning_class_args(TrajectoryPlots, "trajectory_plots")
        parser.add_lightning_class_args(PredictionWriter, "prediction_writer")
        parser.add_lightning_class_args(StopOnLowLR, "stop_on_low_lr")
        parser.set_defaults(
            {
                "model": {"class_path": "movo.lightning.VisualOdometryTask"},
                "data": {"class_path": "movo.lightning.SyntheticDataModule"},
            }
        )

    def before_fit(self) -> None:
        self._resolve_last_checkpoint("fit")

    def before_validate(self) -> None:
        self._resolve_last_checkpoint("validate")

    def before_test(self) -> None:
        self._resolve_last_checkpoint("test")

    def before_predict(self) -> None:
        self._resolve_last_checkpoint("predict")

    def _resolve_last_checkpoint(self, subcommand: str) -> None:
        config = self.config_init[subcommand]
        if config.get("ckpt_path") != "last":
            return
        trainer = self.trainer
        explicit = [
            Path(cb.dirpath)
            for cb in trainer.checkpoint_callbacks
            if isinstance(cb, ModelCheckpoint) and cb.dirpath
        ]
        logger = trainer.loggers[0] if trainer.loggers else None
        if explicit:
            # Checkpoints go to a fixed folder: every run writes its last.ckpt there.
            found = [p for p in map(_last_in, explicit) if p is not None]
            if not found:
                folders = ", ".join(str(p) for p in explicit)
                raise FileNotFoundError(
                    f"--ckpt_path last: no last.ckpt in the checkpoint folder(s) {folders}"
                )
            config["ckpt_path"] = str(max(found, key=lambda p: p.stat().st_mtime))
            return
        if logger is None:
            folder = Path(trainer.default_root_dir) / "checkpoints"
            last = _last_in(folder)
            if last is None:
                raise FileNotFoundError(f"--ckpt_path last: no last.ckpt in {folder}")
            config["ckpt_path"] = str(last)
            return
        if not isinstance(logger, CSVLogger | TensorBoardLogger):
            raise ValueError(
                f"--ckpt_path last: cannot find the last checkpoint of a {type(logger).__name__}; pass the "
                "checkpoint's path as --ckpt_path"
            )
        # The folder ModelCheckpoint writes into: <save_dir>/<name>/<version>/checkpoints.
        root = Path(logger.save_dir or trainer.default_root_dir) / str(logger.name)
        if logger._version is not None:  # a version given in the config: its folder only
            version = logger._version if isinstance(logger._version, str) else f"version_{logger._version}"
            last = _last_in(root / version / "checkpoints")
            if last is None:
                raise FileNotFoundError(f"--ckpt_path last: no last.ckpt in {root / version / 'checkpoints'}")
            config["ckpt_path"] = str(last)
            return
        last, version = find_last_checkpoint(root)
        config["ckpt_path"] = str(last)
        if subcommand != "fit":
            return
        # Continue the run in its own folder (the checkpoint callback's state, e.g. best_model_path, is only
        # restored when the folder is the same). The loggers read ``_version`` when they first need it.
        logger._version = int(version.removeprefix("version_"))
        metrics = root / version / "metrics.csv"
        if isinstance(logger, CSVLogger) and metrics.is_file() and rank_zero_only.rank == 0:
            # Lightning's CSV writer deletes the metrics.csv of a folder it reopens: keep the earlier part.
            index = 1
            while (kept := metrics.with_name(f"metrics-{index}.csv")).exists():
                index += 1
            metrics.rename(kept)
            print(
                f"movo {subcommand}: resuming {last}; the earlier {metrics.name} is kept as {kept}",
                file=sys.stderr,
            )
        elif rank_zero_only.rank == 0:
            print(f"movo {subcommand}: resuming {last}", file=sys.stderr)


def lightning_main(argv: Sequence[str] | None = None, run: bool = True) -> MovoCLI:
    """Run ``movo fit|validate|test|predict`` (``argv`` includes the subcommand).

    Args:
        argv: e.g. ``["fit", "--config", "examples/configs/quickstart.yaml"]``; ``None`` reads ``sys.argv``.
        run: run the subcommand (``False`` only parses and instantiates; ``argv`` then has no subcommand).

    Returns:
        The ``LightningCLI`` object (``cli.trainer``, ``cli.model``, ``cli.datamodule``).
    """
    with warnings.catch_warnings():
        # Called from Python (tests, notebooks) while sys.argv holds another program's arguments.
        warnings.filterwarnings("ignore", message="LightningCLI's args parameter is intended")
        return MovoCLI(
            VisualOdometryTask,
            VODataModule,
            subclass_mode_model=True,
            subclass_mode_data=True,
            seed_everything_default=0,
            save_config_kwargs={"overwrite": True},
            args=None if argv is None else list(argv),
            run=run,
            auto_configure_optimizers=False,
        )


def user_error(error: BaseException) -> BaseException | None:
    """The error to show a user of ``movo fit``: a :class:`DataConfigError` (data that cannot be read as
    configured), or the movo error that jsonargparse wrapped into its "Does not validate against any of
    the Union subtypes" report while building the model or the data module; ``None`` for anything else
    (a bug keeps its traceback). The command line (:mod:`movo.cli`) prints it alone, with exit status 2.

    Example:
        >>> try:
        ...     try:
        ...         raise DataConfigError("data.root: give the folder")
        ...     except DataConfigError as inner:
        ...         raise ValueError("Does not validate against any of the Union subtypes") from inner
        ... except ValueError as outer:
        ...     print(user_error(outer))
        data.root: give the folder
    """
    seen: set[int] = set()
    current: BaseException | None = error
    wrapped = False
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        if isinstance(current, DataConfigError):
            return current
        if wrapped and _raised_by_movo(current):
            return current
        wrapped = wrapped or "Does not validate against any of the Union subtypes" in str(current)
        current = current.__cause__ or current.__context__
    return None


def _raised_by_movo(error: BaseException) -> bool:
    """Whether ``error`` was raised by movo's own code (the innermost frame of its traceback)."""
    traceback = error.__traceback__
    if traceback is None:
        return False
    while traceback.tb_next is not None:
        traceback = traceback.tb_next
    package = Path(__file__).resolve().parents[1]
    return Path(traceback.tb_frame.f_code.co_filename).resolve().is_relative_to(package)
