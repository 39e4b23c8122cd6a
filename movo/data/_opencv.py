"""OpenCV, the optional ``opencv`` extra: the module (or ``None`` without it) and the error to raise then.

Modules that use OpenCV import ``cv2`` from here, so that "is it installed" is answered once, and raise
:func:`missing_opencv` where a feature needs it.
"""

from __future__ import annotations

try:  # the ``opencv`` extra
    import cv2
except ImportError:  # pragma: no cover - exercised only without the extra
    cv2 = None

__all__ = ["cv2", "missing_opencv"]


def missing_opencv(what: str, instead: str | None = None) -> ImportError:
    """The error for a feature that needs OpenCV when it is not installed.

    Args:
        what: the feature, as the message starts (``"OpenCVDISFlow"``, ``"calib.txt: distortion ..."``).
        instead: what the user can do without OpenCV, appended after ", or".

    Example:
        >>> str(missing_opencv("undistort=True"))
        "undistort=True needs OpenCV: install the 'opencv' extra (pip install 'movo[opencv]')"
    """
    message = f"{what} needs OpenCV: install the 'opencv' extra (pip install 'movo[opencv]')"
    return ImportError(message if instead is None else f"{message}, or {instead}")
