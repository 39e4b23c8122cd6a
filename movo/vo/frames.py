"""Frame pairs of one sequence for odometry: each frame read once, flow computed ahead in a thread.

A :class:`~movo.data.FramePairDataset` builds a sample per pair and so reads, decodes and resizes every
frame twice (once as frame t, once as t+1). :class:`PairStream` reads each frame once through the
dataset's per-frame access (``image``, ``frame_depth``, ``camera_matrix``, all at the size the dataset
owns), runs the
flow estimator on consecutive frames and hands the pairs over through a bounded queue filled by a
background thread, so that reading and flow overlap with the pose estimation of the previous pairs
(OpenCV, PNG decoding and torch release the GIL). It never reads ground truth: the pairs carry no
``T_rel`` or ``pose``.

What a dataset must offer is written down as two protocols: :class:`FrameSource` (sequences, frame
counts, times, ``make_sample``) and :class:`FrameReader` (a source with per-frame access: every movo
reader). Sources without per-frame access (e.g. :class:`~movo.data.SyntheticDataset`, or a reader whose
flow comes from its own files) are read through ``make_sample(sequence, t, t + 1)``, with the
ground-truth keys removed.
"""

from __future__ import annotations

import queue
import threading
from collections import deque
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch

from movo.sample import valid_pixels

__all__ = ["GROUND_TRUTH_KEYS", "FrameReader", "FrameSource", "PairStream", "collate_pairs"]

#: sample keys that hold ground truth: never handed to a method.
GROUND_TRUTH_KEYS = ("T_rel", "pose")
_END = object()


@runtime_checkable
class FrameSource(Protocol):
    """What odometry reads of any dataset: its sequences, their frame counts and times, and the sample of
    a pair (:class:`~movo.data.SyntheticDataset`, every :class:`~movo.data.FramePairDataset`).

    ``flow_estimator`` is the dataset's own flow estimator, or ``None`` (then ``make_sample`` gives the
    flow of the reader's files, where it has any).
    """

    flow_estimator: Any

    @property
    def sequences(self) -> list[str]: ...

    def num_frames(self, sequence: str) -> int: ...

    def timestamps(self, sequence: str) -> np.ndarray | None: ...

    def make_sample(self, sequence: str, frame: int, frame_next: int) -> dict[str, Any]: ...


@runtime_checkable
class FrameReader(FrameSource, Protocol):
    """A :class:`FrameSource` with per-frame access and optional ground truth: every movo reader
    (:class:`~movo.data.FramePairDataset`). :class:`PairStream` reads each of its frames once."""

    def image(self, sequence: str, frame: int) -> torch.Tensor: ...

    def frame_depth(
        self, sequence: str, frame: int, image: torch.Tensor | None = None
    ) -> torch.Tensor | None: ...

    def camera_matrix(self, sequence: str) -> torch.Tensor: ...

    def has_ground_truth(self, sequence: str) -> bool: ...

    def trajectory(self, sequence: str) -> np.ndarray: ...


class PairStream:
    """Iterate over the consecutive pairs (t, t+1) of a sequence, from frame ``start`` on.

    **Convention:** each item is a sample-schema dict without ground truth: ``image``, ``image_next``
    (3, H, W), ``camera_matrix`` (3, 3), ``flow`` (2, H, W) and ``valid`` (1, H, W) when there is a flow
    estimator (or the dataset's own flow), ``depth`` (1, H, W) when ``depth`` is true and the dataset has
    a depth source, ``sequence``, ``frame`` (t) and, where the dataset has times, ``timestamp``. Invalid
    flow is 0 and false in ``valid``; pixels without depth are false in ``valid`` (as in the readers).

    Args:
        dataset: a frame-pair dataset.
        sequence: the sequence to read.
        flow_estimator: ``estimator(image, image_next) -> flow``; ``None`` uses the dataset's own flow.
        depth: read depth (the solver needs it; a flow-only network does not).
        start: index of the first frame t.
        prefetch: pairs read ahead (queue length); 0 reads in the calling thread.
        workers: threads decoding frames (ahead of the thread computing the flow).

    Example:
        >>> from movo.data import SyntheticDataset
        >>> ds = SyntheticDataset("indoor", sequence_length=3, image_size=(24, 32))
        >>> [pair["frame"] for pair in PairStream(ds, ds.sequences[0], prefetch=0)]
        [0, 1]
    """

    def __init__(
        self,
        dataset: FrameSource,
        sequence: str,
        flow_estimator: Any = None,
        depth: bool = True,
        start: int = 0,
        prefetch: int = 8,
        workers: int = 1,
    ) -> None:
        self.dataset = dataset
        self.sequence = sequence
        self.flow_estimator = flow_estimator
        self.depth = bool(depth)
        self.num_frames = int(dataset.num_frames(sequence))
        if not 0 <= start < max(self.num_frames - 1, 1):
            raise ValueError(f"start must be a frame in 0 .. {self.num_frames - 2}, got {start}")
        self.start = int(start)
        self.prefetch = int(prefetch)
        self.workers = int(workers)
        self.timestamps = dataset.timestamps(sequence)
        own_flow = flow_estimator is None and dataset.flow_estimator is None
        self._per_frame = isinstance(dataset, FrameReader) and not own_flow

    def __len__(self) -> int:
        return max(self.num_frames - 1 - self.start, 0)

    # -- reading ------------------------------------------------------------------------------------
    def _frame(self, frame: int) -> tuple[torch.Tensor, torch.Tensor | None]:
        image = self.dataset.image(self.sequence, frame)
        depth = self.dataset.frame_depth(self.sequence, frame, image) if self.depth else None
        return image, depth

    def _pairs(self) -> Iterator[dict[str, Any]]:
        if not self._per_frame:
            for frame in range(self.start, self.num_frames - 1):
                sample = self.dataset.make_sample(self.sequence, frame, frame + 1)
                for key in GROUND_TRUTH_KEYS:
                    sample.pop(key, None)
                if not self.depth:
                    sample.pop("depth", None)
                    sample.pop("depth_next", None)
                if self.flow_estimator is not None:
                    sample["flow"] = self.flow_estimator(sample["image"], sample["image_next"]).float()
                    sample.pop("valid", None)  # the mask of the dataset's own flow
                yield self._finish(sample, frame)
            return
        camera_matrix = self.dataset.camera_matrix(self.sequence)
        estimator = self.flow_estimator or self.dataset.flow_estimator
        with ThreadPoolExecutor(max(self.workers, 1), thread_name_prefix="movo-frame-reader") as pool:
            frames = range(self.start, self.num_frames)
            # frames are decoded ahead by the pool while this thread computes the flow of the last pair
            ahead = deque(pool.submit(self._frame, f) for f in frames[: self.workers * 2 + 1])
            submitted = len(ahead)
            try:
                image, depth = ahead.popleft().result()
                for frame in range(self.start, self.num_frames - 1):
                    if submitted < len(frames):
                        ahead.append(pool.submit(self._frame, frames[submitted]))
                        submitted += 1
                    image_next, depth_next = ahead.popleft().result()
                    sample: dict[str, Any] = {
                        "image": image,
                        "image_next": image_next,
                        "camera_matrix": camera_matrix,
                        "sequence": self.sequence,
                        "frame": frame,
                    }
                    if depth is not None:
                        sample["depth"] = depth
                    if depth_next is not None:
                        sample["depth_next"] = depth_next
                    sample["flow"] = estimator(image, image_next).float()
                    yield self._finish(sample, frame)
                    image, depth = image_next, depth_next
            finally:
                for future in ahead:
                    future.cancel()

    def _finish(self, sample: dict[str, Any], frame: int) -> dict[str, Any]:
        if "flow" in sample:
            sample["flow"], sample["valid"] = valid_pixels(
                sample["flow"], sample.get("depth"), sample.get("valid")
            )
        if self.timestamps is not None:
            sample["timestamp"] = torch.tensor(float(self.timestamps[frame]), dtype=torch.float64)
        return sample

    def __iter__(self) -> Iterator[dict[str, Any]]:
        if self.prefetch <= 0:
            yield from self._pairs()
            return
        pairs: queue.Queue = queue.Queue(maxsize=self.prefetch)
        stop = threading.Event()

        def produce() -> None:
            try:
                for pair in self._pairs():
                    while not stop.is_set():
                        try:
                            pairs.put(pair, timeout=0.1)
                            break
                        except queue.Full:
                            continue
                    if stop.is_set():
                        return
                pairs.put(_END)
            except BaseException as error:  # handed to the consumer, raised there
                pairs.put(error)

        thread = threading.Thread(target=produce, name="movo-pair-reader", daemon=True)
        thread.start()
        try:
            while True:
                item = pairs.get()
                if item is _END:
                    return
                if isinstance(item, BaseException):
                    raise item
                yield item
        finally:
            stop.set()
            thread.join(timeout=5)


def collate_pairs(pairs: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack a list of pairs into a batch (tensors gain a leading B; ``sequence`` becomes a list).

    Example:
        >>> batch = collate_pairs([{"flow": torch.zeros(2, 4, 4), "frame": 0, "sequence": "a"}] * 3)
        >>> batch["flow"].shape, batch["frame"].tolist(), batch["sequence"]
        (torch.Size([3, 2, 4, 4]), [0, 0, 0], ['a', 'a', 'a'])
    """
    batch: dict[str, Any] = {}
    for key in pairs[0]:
        values = [pair[key] for pair in pairs]
        if isinstance(values[0], torch.Tensor):
            batch[key] = torch.stack(values)
        elif isinstance(values[0], int):
            batch[key] = torch.tensor(values, dtype=torch.int64)
        else:
            batch[key] = values
    return batch
