"""Input validation shared by the geometry ops: every error names the offending argument."""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import torch


def check_tensor(x: object, name: str) -> torch.Tensor:
    """Raise ``TypeError`` unless ``x`` is a tensor with a floating dtype."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if not x.is_floating_point():
        raise TypeError(f"{name} must have a floating dtype, got {x.dtype}")
    return x


def check_shape(x: torch.Tensor, name: str, pattern: Sequence[int | str]) -> None:
    """Raise ``ValueError`` unless ``x`` matches ``pattern``.

    ``pattern`` holds ints (fixed sizes) and strings (any size); a leading ``"..."`` matches any number of
    leading dimensions (at least zero).
    """
    pattern = list(pattern)
    leading = bool(pattern) and pattern[0] == "..."
    fixed = pattern[1:] if leading else pattern
    shape = tuple(x.shape)
    ok = len(shape) >= len(fixed) if leading else len(shape) == len(fixed)
    if ok:
        tail = shape[len(shape) - len(fixed) :]
        ok = all(not isinstance(p, int) or p == s for p, s in zip(fixed, tail))
    if not ok:
        expected = "(" + ", ".join(str(p) for p in pattern) + ")"
        raise ValueError(f"{name} must have shape {expected}, got {shape}")


def check_same_device(**tensors: torch.Tensor) -> None:
    """Raise ``ValueError`` unless all tensors are on one device, naming the first one that differs."""
    names = list(tensors)
    first = tensors[names[0]].device
    for name in names[1:]:
        if tensors[name].device != first:
            raise ValueError(
                f"{name} is on {tensors[name].device} but {names[0]} is on {first}: move them to one device"
            )


def check_batch(name: str, x: torch.Tensor, batch: int, reference: str) -> None:
    """Raise ``ValueError`` unless ``x.shape[0] == batch``."""
    if x.shape[0] != batch:
        raise ValueError(f"{name} has batch size {x.shape[0]} but {reference} has {batch}")


def compute_dtype(*tensors: torch.Tensor) -> torch.dtype:
    """The dtype to compute in: the promotion of the inputs, and at least float32 (half inputs are upcast)."""
    dtype = torch.float32
    for t in tensors:
        dtype = torch.promote_types(dtype, t.dtype)
    return dtype


class _SaturatingCast(torch.autograd.Function):
    """``x.to(dtype)`` whose backward clamps the gradient into the finite range of ``x``'s dtype."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        ctx.input_dtype = x.dtype
        return x.to(dtype)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        limit = torch.finfo(ctx.input_dtype).max
        return grad.clamp(-limit, limit).to(ctx.input_dtype), None


def upcast(x: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """Cast ``x`` to the compute ``dtype``; for float16 / bfloat16 inputs the gradient, cast back to the
    input dtype, saturates at that dtype's largest finite value instead of overflowing to inf."""
    if x.dtype in (torch.float16, torch.bfloat16) and x.dtype != dtype and x.requires_grad:
        return _SaturatingCast.apply(x, dtype)
    return x.to(dtype)


#: Smallest focal length ``fx``, ``fy`` accepted, in pixels. A pinhole image 1 px wide would need a field of
#: view of 179.9 degrees to come below it; smaller values are focal lengths in other units (metres) or broken
#: intrinsics, and their ``1 / f`` would let gradients overflow float32.
MIN_FOCAL_LENGTH = 1e-3

#: Largest normalized coordinate ``|x| = |u - cx| / fx`` (and ``|y|``) of a usable point: a ray within 1e-6
#: rad of 90 degrees off the optical axis. Pixels of the image must lie within it (the intrinsics are
#: checked), and a flow or a projection that lands beyond it is invalid. It keeps every product of the motion
#: maps (and of their derivatives) inside float32's range.
MAX_NORMALIZED_COORDINATE = 1e6

#: Largest normalized flow ``|du| / fx`` (and ``|dv| / fy``) the motion maps use: the largest displacement
#: between two points within ``MAX_NORMALIZED_COORDINATE``, so that every valid rigid flow is usable.
MAX_NORMALIZED_FLOW = 2 * MAX_NORMALIZED_COORDINATE

#: Largest depth (metres) counted as a measurement; larger ones, like 0, negative, NaN and inf, mean unknown.
MAX_DEPTH = 1e10

#: Smallest singularity threshold ``eps`` of the motion maps (normalized coordinates); below it the
#: derivatives of ``t_z|x``, ``t_z|y`` next to the singular row and column (``~ d / eps^2``) overflow float32.
MIN_EPS = 1e-6

#: Tolerance of the zero entries and of ``K[2, 2] = 1`` (relative to the focal length for the skew entries).
_STRUCTURE_TOLERANCE = 1e-5


def check_intrinsics(
    camera_matrix: torch.Tensor, name: str = "camera_matrix", image_size: tuple[int, int] | None = None
) -> None:
    """Raise ``ValueError`` unless ``camera_matrix`` is a pinhole K that the geometry ops can use.

    The policy, per batch element (tolerance 1e-5, relative to ``fx`` / ``fy`` for the skew entries):

    - every entry is finite;
    - ``fx, fy >= MIN_FOCAL_LENGTH`` (1e-3 px);
    - zero skew: ``K[0, 1] = K[1, 0] = 0`` (the ops use ``x = (u - cx) / fx``, ``y = (v - cy) / fy`` and would
      otherwise ignore the entries silently);
    - last row ``(0, 0, 1)``;
    - with ``image_size = (H, W)``: every pixel lies within ``MAX_NORMALIZED_COORDINATE`` (1e6) focal lengths
      of the principal point, ``max(|cx|, |W - 1 - cx|) <= 1e6 fx`` and likewise for ``y``.

    One device synchronization per call. Skipped while ``torch.compile`` or ``torch.jit.trace`` traces the
    caller: a value check is data-dependent and would break the graph, so compiled and traced calls do not
    catch bad intrinsics.
    """
    if torch.compiler.is_compiling() or torch.jit.is_tracing():
        return
    K = camera_matrix.detach()
    K = K.to(compute_dtype(K))  # float16's range would overflow the products below
    fx, fy, cx, cy = K[..., 0, 0], K[..., 1, 1], K[..., 0, 2], K[..., 1, 2]
    tol = _STRUCTURE_TOLERANCE
    checks = [
        torch.isfinite(K).flatten(-2).all(-1),
        (fx >= MIN_FOCAL_LENGTH) & (fy >= MIN_FOCAL_LENGTH),
        (K[..., 0, 1].abs() <= tol * fx) & (K[..., 1, 0].abs() <= tol * fy),
        (K[..., 2, 0].abs() <= tol) & (K[..., 2, 1].abs() <= tol) & ((K[..., 2, 2] - 1).abs() <= tol),
    ]
    if image_size is not None:
        height, width = image_size
        limit = MAX_NORMALIZED_COORDINATE
        reach_x = torch.maximum(cx.abs(), (width - 1 - cx).abs())
        reach_y = torch.maximum(cy.abs(), (height - 1 - cy).abs())
        checks.append((reach_x <= limit * fx) & (reach_y <= limit * fy))
    passed = torch.stack([c.reshape(-1).all() for c in checks]).tolist()  # the one synchronization
    if all(passed):
        return
    failed = passed.index(False)
    where = f"{name}[{_first_false(checks[failed])}]"
    if failed == 0:
        raise ValueError(f"{name} must be finite, but {where} is {_entries(camera_matrix, checks[0])}")
    if failed == 1:
        raise ValueError(
            f"{name} must have fx and fy (K[..., 0, 0], K[..., 1, 1]) >= {MIN_FOCAL_LENGTH:g} px, "
            f"but {where} has fx = {_value(fx, checks[1])}, fy = {_value(fy, checks[1])}"
        )
    if failed == 2:
        raise ValueError(
            f"{name} must have zero skew, K[..., 0, 1] = K[..., 1, 0] = 0 (movo's pinhole model has "
            f"none), but {where} has K[0, 1] = {_value(K[..., 0, 1], checks[2])}, "
            f"K[1, 0] = {_value(K[..., 1, 0], checks[2])}"
        )
    if failed == 3:
        raise ValueError(f"{name} must have the last row (0, 0, 1), but {where} is {_entries(K, checks[3])}")
    raise ValueError(
        f"{name} puts pixels of the {image_size[0]} x {image_size[1]} image more than "
        f"{MAX_NORMALIZED_COORDINATE:g} focal lengths from the principal point: {where} has "
        f"fx = {_value(fx, checks[4])}, fy = {_value(fy, checks[4])}, cx = {_value(cx, checks[4])}, "
        f"cy = {_value(cy, checks[4])}"
    )


def _first_false(ok: torch.Tensor) -> str:
    index = torch.nonzero(~ok.reshape(ok.shape or (1,)))[0].tolist()
    return ", ".join(str(i) for i in index)


def _value(x: torch.Tensor, ok: torch.Tensor) -> float:
    return x.reshape(ok.shape or (1,))[~ok.reshape(ok.shape or (1,))][0].item()


def _entries(K: torch.Tensor, ok: torch.Tensor) -> list:
    return K.reshape(*(ok.shape or (1,)), 3, 3)[~ok.reshape(ok.shape or (1,))][0].tolist()


def check_eps(eps: float) -> None:
    """Raise ``ValueError`` unless the motion maps' ``eps`` is a finite number ``>= MIN_EPS``."""
    if not (isinstance(eps, numbers.Real) and not isinstance(eps, bool) and MIN_EPS <= eps < math.inf):
        raise ValueError(f"eps must be a finite number >= {MIN_EPS:g} (normalized coordinates), got {eps!r}")


def check_min_depth(min_depth: float) -> None:
    """Raise ``ValueError`` unless ``min_depth`` is a finite number > 0 (metres)."""
    if not (
        isinstance(min_depth, numbers.Real) and not isinstance(min_depth, bool) and 0 < min_depth < math.inf
    ):
        raise ValueError(f"min_depth must be a finite number > 0 (metres), got {min_depth!r}")


def check_image_size(value: object, name: str = "image_size", *, minimum: int = 1) -> tuple[int, int]:
    """``value`` as an ``(H, W)`` pair of ints ``>= minimum``; ``ValueError`` naming ``name`` otherwise.

    The one validator of image sizes in movo (camera intrinsics, resizing, readers, the synthetic scenes,
    the networks' input sizes, the data modules). Accepts any length-2 sequence of integral values (Python
    or NumPy ints, integral floats such as ``90.0`` from a YAML file); refuses bools, fractional values,
    strings and other lengths.

    Example:
        >>> check_image_size([90, 160])
        (90, 160)
    """
    try:
        items = tuple(value)  # type: ignore[arg-type]
    except TypeError:
        items = ()
    ok = len(items) == 2 and not isinstance(value, str | bytes)
    sizes: list[int] = []
    for item in items if ok else ():
        if isinstance(item, bool) or not isinstance(item, numbers.Real) or not float(item).is_integer():
            ok = False
            break
        sizes.append(int(item))
    if not ok or min(sizes) < minimum:
        raise ValueError(f"{name} must be (H, W) with ints >= {minimum}, got {value!r}")
    return sizes[0], sizes[1]


def check_inputs(**specs: tuple[torch.Tensor, Sequence[int | str]]) -> None:
    """The argument checks of a batched op: floating tensors, shapes, one batch size, one (H, W), one device.

    ``specs`` maps each argument's name to ``(value, pattern)`` (patterns of :func:`check_shape`). The first
    argument is the reference: every other one with a ``"B"`` in its pattern must have its batch size, and
    every one ending in ``"H", "W"`` its (H, W) when the first ends so too. Each step checks all arguments
    before the next step starts (types, then shapes, then sizes, then devices).

    Example:
        >>> depth, K = torch.ones(2, 1, 4, 5), torch.eye(3)[None]
        >>> check_inputs(depth=(depth, ["B", 1, "H", "W"]), camera_matrix=(K, ["B", 3, 3]))
        Traceback (most recent call last):
        ...
        ValueError: camera_matrix has batch size 1 but depth has 2
    """
    for name, (value, _) in specs.items():
        check_tensor(value, name)
    for name, (value, pattern) in specs.items():
        check_shape(value, name, pattern)
    (first, (reference, first_pattern)), *others = specs.items()
    spatial = list(first_pattern[-2:]) == ["H", "W"]
    for name, (value, pattern) in others:
        if "B" in pattern:
            check_batch(name, value, reference.shape[0], first)
        if spatial and list(pattern[-2:]) == ["H", "W"] and value.shape[-2:] != reference.shape[-2:]:
            raise ValueError(
                f"{name} is {tuple(value.shape[-2:])} (H, W) but {first} is {tuple(reference.shape[-2:])}"
            )
    check_same_device(**{name: value for name, (value, _) in specs.items()})
