"""The add-on's one door to the depthkey core (bundled as a wheel; a source checkout works too).

Until the core has a reader for result EXRs, the small helpers at the end read a result's
channel list, its size and one pixel with OpenImageIO, the core's own EXR library.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


class CoreMissing(Exception):
    """The depthkey core (or one of its dependencies) cannot be imported."""


def depthkey():
    """Import and return the ``depthkey`` package, or raise CoreMissing with a one-line reason."""
    try:
        import depthkey as dk
    except ImportError as exc:
        checkout = Path(__file__).resolve().parent.parent
        if (checkout / "depthkey" / "__init__.py").is_file() and str(checkout) not in sys.path:
            sys.path.append(str(checkout))  # running from a source checkout
            try:
                import depthkey as dk
            except ImportError as exc2:
                raise CoreMissing(f"the depthkey core cannot be imported ({exc2})") from None
        else:
            raise CoreMissing(
                f"the depthkey core cannot be imported ({exc}); install the depthkey extension zip built by `make addon`"
            ) from None
    return dk


def error_types() -> tuple[type, ...]:
    """Exceptions whose message is meant for the user as it is."""
    try:
        return (depthkey().errors.DepthKeyError, CoreMissing, OSError, ValueError)
    except CoreMissing:
        return (CoreMissing, OSError, ValueError)


def _header(path: str | os.PathLike):
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(os.fspath(path))
    if inp is None:
        raise OSError(f"{path}: cannot open ({oiio.geterror().strip()})")
    try:
        return inp.spec()
    finally:
        inp.close()


def result_channels(path: str | os.PathLike) -> list[str]:
    """Channel names of a result EXR (``R, G, B, depth.Z, key.A ...``)."""
    return list(_header(path).channelnames)


def result_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) of a result EXR's display window: the plate's frame, the render size to match.

    (Blender reports no size for a multilayer EXR until its pixels are first drawn.)"""
    spec = _header(path)
    return int(spec.full_width), int(spec.full_height)


def read_pixel(path: str | os.PathLike, channel: str, x: int, y: int) -> float:
    """Value of ``channel`` at pixel column ``x``, row ``y`` (0 = top row) of a result EXR."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(os.fspath(path))
    if inp is None:
        raise OSError(f"{path}: cannot open ({oiio.geterror().strip()})")
    try:
        spec = inp.spec()
        names = list(spec.channelnames)
        if channel not in names:
            raise ValueError(f"{path}: no channel {channel!r} (found {', '.join(names)})")
        if not (0 <= x < spec.width and 0 <= y < spec.height):
            raise ValueError(f"pixel ({x}, {y}) is outside the {spec.width}x{spec.height} image")
        c = names.index(channel)
        px = inp.read_scanline(spec.y + y, 0, "float")
        return float(px[x, c])
    finally:
        inp.close()
