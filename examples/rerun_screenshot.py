"""Screenshot of a recording in the Rerun viewer, without a display: the figure of docs/odometry.md.

    python examples/rerun_screenshot.py RUN.rrd docs/odometry_rerun.png [--window-size 1600x900]

Starts the viewer of the ``rerun`` extra headless (an off-screen window; on a machine without a GPU it
renders through a software Vulkan driver such as Mesa's lavapipe, ``WGPU_BACKEND=vulkan``), opens the
recording with the layout ``movo odometry --rerun`` stored in it, waits for it to load and paint, saves
what the viewer shows, and reduces the PNG to 256 colours.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--window-size", default="1600x900")
    parser.add_argument(
        "--wait", type=float, default=30.0, help="seconds to load and paint (software rendering)"
    )
    parser.add_argument("--port", type=int, default=9877)
    args = parser.parse_args(argv)

    import rerun as rr
    from PIL import Image

    viewer = rr.Viewer.spawn(headless=True, port=args.port, extra_args=["--window-size", args.window_size])
    try:
        viewer.open(str(args.recording.resolve()))
        time.sleep(args.wait)
        viewer.save_screenshot(str(args.png.resolve()))
    finally:
        viewer.quit()
    Image.open(args.png).convert("RGB").quantize(256).save(args.png, optimize=True)
    print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
