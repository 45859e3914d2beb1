"""The ``depthkey`` command line.

Every failure on bad input prints one line ``depthkey: error: ...`` to stderr and exits
non-zero; no traceback reaches the user unless ``--debug`` is given.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback

from . import __version__
from .errors import DepthKeyError

EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_INTERNAL = 70


def _ranges(frames: list[int]) -> str:
    """[1001, 1002, 1003, 1007] -> '1001-1003, 1007'."""
    out, start = [], frames[0]
    for a, b in zip(frames, frames[1:] + [None]):
        if b != a + 1:
            out.append(f"{start}-{a}" if a != start else f"{a}")
            start = b
    return ", ".join(out)


def _windows_line(x, y, W, H, full) -> str:
    dx, dy, dw, dh = full
    return f"windows:      data {W}x{H} at ({x},{y}), display {dw}x{dh} at ({dx},{dy})"


def _depth_line(d) -> str:
    import numpy as np

    ok = np.isfinite(d)
    if not ok.any():
        return "depth:        no pixel has a depth"
    v = d[ok]
    line = f"depth range:  {v.min():.3f} .. {v.max():.3f} m (median {float(np.median(v)):.3f} m)"
    return line + (f", {int((~ok).sum())} px without depth" if not ok.all() else "")


def _header_of(path: str):
    """The first part's OpenImageIO spec, or None when OpenImageIO cannot open the file (the plate
    reader then says why)."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        oiio.geterror()
        return None
    try:
        return inp.spec()
    finally:
        inp.close()


def _describe_result(path: str, spec) -> None:
    """``depthkey info`` on a result EXR that ``depthkey process`` wrote."""
    import numpy as np
    import OpenImageIO as oiio

    names = list(spec.channelnames)
    attr = spec.getattribute
    print(f"result:       {os.path.abspath(path)}")
    src = attr("depthkey:source")
    print(f"made by:      depthkey process, method {attr('depthkey:method')}" + (f", from {src}" if src else ""))
    print(f"raster:       {spec.width}x{spec.height}")
    full = (spec.full_x, spec.full_y, spec.full_width, spec.full_height)
    if (spec.x, spec.y, spec.width, spec.height) != full:
        print(_windows_line(spec.x, spec.y, spec.width, spec.height, full))
    layers = sorted({n.split(".")[0] for n in names if n.startswith("layer")})
    plain = [n for n in names if not n.startswith("layer")]
    print(f"channels:     {', '.join(plain)}" + (f" + {len(layers)} depth layers (RGBA)" if layers else ""))
    inp = oiio.ImageInput.open(path)
    try:
        def channel(name):
            i = names.index(name)
            return np.asarray(inp.read_image(0, 0, i, i + 1, oiio.FLOAT))[..., 0]

        if "depth.Z" in names:
            print(_depth_line(channel("depth.Z")))
        if "key.A" in names:
            k = channel("key.A")
            near, far = attr("depthkey:keyNear"), attr("depthkey:keyFar")
            rng = f"{near:g} .. {far:g} m, " if near is not None and far is not None else ""
            print(f"key:          {rng}{100 * float(np.mean(k > 0.5)):.1f} % of the pixels keyed")
        if "confidence.A" in names:
            c = channel("confidence.A")
            print(f"confidence:   median {float(np.median(c)):.2f} (the share of its superpixel's ToF votes that agree); "
                  f"{100 * float(np.mean(c < 0.5)):.1f} % of the pixels below 0.5: uncertain, worth a look")
    finally:
        inp.close()
    if attr("depthkey:layers"):
        print(f"layers:       {attr('depthkey:layers').replace(';', ', ')}")
    pooled = attr("depthkey:temporalFrames")
    if pooled is not None:
        mean = attr("depthkey:temporalMeanFrames")
        print("temporal:     " + ("no neighbour frame found on disk: the ToF is this frame's alone" if pooled == "none" else
                                  f"ToF pooled with frames {pooled.replace(',', ', ')}"
                                  + (f" ({mean:g} frames a sample on average)" if mean is not None else "")))
    print(f"encoding:     {attr('depthkey:colorEncoding') or 'linear-rec709'}")
    frame = attr("depthkey:frame")
    if frame is None:
        frame = attr("frame")
    if frame is not None:
        print(f"frame:        {frame}")
    tc = spec.get_string_attribute("smpte:TimeCode")
    if tc:
        print(f"timecode:     {tc}")


def _describe_deep(path: str) -> None:
    """``depthkey info`` on a deep EXR."""
    import numpy as np

    from .deep import read_deep

    deep = read_deep(path)
    H, W = deep.shape
    counts = np.asarray(deep.counts)
    print(f"deep image:   {os.path.abspath(path)}")
    src = deep.attributes.get("depthkey:source")
    if src:
        print(f"made by:      depthkey process --deep, from {src}")
    print(f"raster:       {W}x{H}")
    full = (*deep.display_origin, *(deep.display_size or (W, H))) if deep.display_size else (*deep.origin, W, H)
    if (*deep.origin, W, H) != full:
        print(_windows_line(*deep.origin, W, H, full))
    print(f"samples:      {deep.nsamples} ({deep.nsamples / counts.size:.2f} a pixel, at most {int(counts.max())}; "
          f"{int((counts == 0).sum())} px empty), state {deep.state}")
    print(f"channels:     {', '.join(sorted(deep.channels))}")
    if "Z" in deep.channels and deep.nsamples:
        z = np.asarray(deep.channels["Z"], dtype=np.float64)
        print(f"depth range:  {z.min():.3f} .. {z.max():.3f} m")
    enc = deep.attributes.get("depthkey:colorEncoding")
    if enc:
        print(f"encoding:     {enc}")
    frame = deep.attributes.get("depthkey:frame")
    if frame is not None:
        print(f"frame:        {frame}")


def _cmd_info(args) -> int:
    from . import frames as fr
    from .plate import read_plate

    path = args.plate
    if fr.has_token(path):  # a sequence: what is on disk, its gaps, then its first frame
        found = fr.sequence_frames(path)
        if not found:
            raise DepthKeyError(f"{path}: no frame of the sequence found")
        missing = sorted(set(range(found[0], found[-1] + 1)) - set(found))
        print(f"sequence:     {os.path.abspath(path)}: {len(found)} frame{'s' if len(found) != 1 else ''}, "
              f"{found[0]}-{found[-1]}" + (f", missing {_ranges(missing)}" if missing else ", no gaps"))
        path = fr.expand(path, found[0])
    spec = _header_of(path) if os.path.isfile(path) else None
    if spec is not None and spec.deep:
        _describe_deep(path)
        return 0
    if spec is not None and spec.getattribute("depthkey:method") is not None:
        _describe_result(path, spec)
        return 0
    plate = read_plate(path, calibration=args.calibration)
    (W, H), (w, h) = plate.rgb_size, plate.tof_size
    valid = plate.valid
    print(f"plate:        {os.path.abspath(path)}")
    print(f"layout:       {plate.layout}")
    print(f"rgb raster:   {W}x{H}" + (" + alpha" if plate.alpha is not None else ""))
    if plate.origin != (0, 0) or plate.display_window is not None:
        x, y = plate.origin
        print(_windows_line(x, y, W, H, plate.display_window or (x, y, W, H)) + " (kept in the results)")
    print(f"tof raster:   {w}x{h} ({int(valid.sum())} of {w * h} samples valid)")
    if valid.any():
        d = plate.depth[valid]
        print(f"depth range:  {d.min():.3f} .. {d.max():.3f} m (median {float(__import__('numpy').median(d)):.3f} m)")
    extras = [n for n, a in (("confidence", plate.confidence), ("amplitude", plate.amplitude)) if a is not None]
    if extras:
        print(f"tof channels: Z, {', '.join(extras)}")
    print(f"encoding:     {plate.color_encoding}")
    from ._finite import all_finite, describe_not_finite

    if not all_finite(plate.rgb):
        print(f"warning:      the RGB has {describe_not_finite(plate.rgb, origin=plate.origin)}: process refuses it")
    if plate.frame is not None:
        print(f"frame:        {plate.frame}")
    if plate.timecode:
        print(f"timecode:     {plate.timecode}" + (f" @ {plate.fps:g} fps" if plate.fps else ""))
    if plate.ground_truth:
        print(f"ground truth: {', '.join(plate.ground_truth)}")
    print("calibration:  " + plate.calib.describe().replace("\n", "\n              "))
    return 0


def _cmd_process(args) -> int:
    from .frames import has_token
    from .pipeline import ProcessConfig, process_file, process_sequence

    near, far = args.near, args.far
    if args.key is not None:
        if near is not None or far is not None:
            raise DepthKeyError("give the key either as --key NEAR:FAR or as --near/--far, not both")
        near, far = args.key
    config = ProcessConfig(method=args.method, near=near, far=far, softness=args.softness, invert=args.invert,
                           antialias=args.antialias, layers=args.layers, deep=args.deep, fast=args.fast,
                           segmentation=args.segmentation, n_segments=args.superpixels, rgb_encoding=args.rgb_encoding,
                           min_confidence=args.min_confidence, window=args.window, temporal=args.temporal,
                           temporal_tolerance=args.temporal_tolerance)
    if has_token(args.plate):
        def progress(frame, i, count, written, seconds):
            paths = ", ".join(f"{kind} {path}" for kind, path in written.items())
            print(f"frame {frame} ({i + 1}/{count}, {seconds:.1f} s): wrote {paths}", flush=True)

        done = process_sequence(args.plate, args.output, config, frames=args.frames, calibration=args.calibration,
                                preview=args.preview, progress=progress)
        print(f"{len(done)} frame{'s' if len(done) != 1 else ''} written")
        return 0
    if args.frames is not None:
        raise DepthKeyError(f"--frames: the plate {args.plate} has no frame token; give the sequence as shot.####.exr")
    written = process_file(args.plate, args.output, config, calibration=args.calibration, preview=args.preview)
    for kind, path in written.items():
        print(f"wrote {kind}: {path}")
    return 0


def _cmd_bench(args) -> int:
    from .bench import main as bench_main

    return bench_main(args.bench_args)


def _key_range(text: str) -> tuple[float, float]:
    try:
        near, far = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NEAR:FAR in metres, e.g. 1.2:2.05, found {text!r}") from None
    return near, far


def _layers(text: str):
    try:
        if "," not in text and "." not in text:
            return int(text)
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a layer count or depth planes in metres (1.8,2.6), found {text!r}") from None


def _metres(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected metres (a number), found {text!r}") from None
    return value


def _bounded(parse, ok, what: str, bound: str | None = None):
    """An argparse type: ``parse(text)`` must succeed ("expected <what>, found 'text'") and
    ``ok(value)`` hold ("expected <bound, or what>, found text")."""

    def convert(text: str):
        try:
            value = parse(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, found {text!r}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"expected {bound or what}, found {text}")
        return value

    return convert


#: The largest --temporal radius (depthkey.pipeline.MAX_TEMPORAL; a test checks they agree).
MAX_TEMPORAL = 8

_share = _bounded(float, lambda v: 0.0 <= v <= 1.0, "a number from 0 to 1")
_frames_radius = _bounded(int, lambda v: 0 <= v <= MAX_TEMPORAL, f"a whole number of frames from 0 to {MAX_TEMPORAL}")
_positive = _bounded(float, lambda v: 0.0 < v < float("inf"), "a number > 0")
_count = _bounded(int, lambda v: v >= 1, "a whole number", "at least 1")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="depthkey",
        description="Depth keying for RGBD cine plates: ToF depth upscaled to the RGB raster, hard depth keys.",
    )
    parser.add_argument("--version", action="version", version=f"depthkey {__version__}")
    parser.add_argument("--debug", action="store_true", help="show Python tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("info", help="describe a plate (or a result / deep EXR): parts, rasters, calibration, encoding",
                       description="Print what a plate holds: parts, rasters, calibration and colour encoding. On a "
                                   "result or deep EXR of depthkey process: its channels, depth range, key, samples.")
    p.add_argument("plate", help="plate EXR (plate format v1, or Nuke/Blender multilayer with depth), or a sequence "
                                 "shot.####.exr: its frames on disk and gaps, then its first frame")
    p.add_argument("--calibration", metavar="JSON", help="calibration file overriding the header and sidecar")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("process", help="register, upscale and key a plate",
                       description="Register the ToF depth to the RGB raster, upscale it and pull a depth key. "
                                   "Writes one multilayer EXR: R,G,B (scene-linear Rec.709), depth.Z (metres), key.A "
                                   "and the depth layers <layer>.R/G/B/A; optionally a deep EXR.")
    p.add_argument("plate", help="plate EXR, or a sequence: shot.####.exr (#### = the frame, 4 digits; %%04d works too)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.exr",
                   help="result EXR to write (for a sequence, a pattern: out.####.exr)")
    p.add_argument("--frames", metavar="LIST",
                   help="frames of a sequence: 1001-1010, 1001-1010x2, 1001,1005 (default: every frame on disk)")
    p.add_argument("--method", default="superpixel",
                   help="upscaling method (default: superpixel, the maximum-likelihood superpixel upscaler)")
    p.add_argument("--fast", action="store_true",
                   help="superpixel upscaler's preview setting: half-resolution segmentation, about 3x faster")
    p.add_argument("--segmentation", default="slic", metavar="ENGINE",
                   help="superpixel engine: slic (default), seeds, ers or crs")
    p.add_argument("--superpixels", type=_count, metavar="N", help="superpixels per frame (default: one per ToF sample)")
    p.add_argument("--window", choices=("data", "display"), default="data",
                   help="pixel window of the results when the plate's data window differs from its display window "
                        "(overscan): data (default: kept, both windows written, as Nuke expects) or display "
                        "(cropped/padded to the display window, for Blender, whose compositor ignores the windows)")
    p.add_argument("--min-confidence", type=_share, default=0.5, metavar="C",
                   help="superpixel upscaler: ToF samples of the plate's confidence channel below C that lie between "
                        "two surfaces are flying pixels and never vote (default 0.5; 0 ignores the channel)")
    p.add_argument("--temporal", type=_frames_radius, default=0, metavar="N",
                   help="pool each ToF sample with the same sensor pixel in up to N frames before and after (the "
                        "plate's neighbours on disk, by frame number) where the depths agree within the noise: a "
                        "quieter depth and a steadier key on static or slow shots, what moves keeps its own frame's "
                        "sample (default 0: off)")
    p.add_argument("--temporal-tolerance", type=_positive, default=3.0, metavar="K",
                   help="the agreement gate of --temporal, in standard deviations of the difference of two samples "
                        "(default 3)")
    p.add_argument("--near", type=_metres, metavar="M", help="near end of the key in metres")
    p.add_argument("--far", type=_metres, metavar="M", help="far end of the key in metres")
    p.add_argument("--softness", type=_metres, default=0.0, metavar="M", help="key falloff in metres (default 0: hard)")
    p.add_argument("--key", type=_key_range, metavar="NEAR:FAR", help="key the depth range NEAR..FAR metres (same as --near/--far)")
    p.add_argument("--invert", action="store_true", help="invert the key")
    p.add_argument("--antialias", action="store_true",
                   help="anti-alias the key and layers from the RGB, at superpixel boundaries only")
    p.add_argument("--layers", type=_layers, metavar="N|D1,D2..",
                   help="depth layers: a count (split at histogram valleys) or depth planes in metres, e.g. 1.8,2.6")
    p.add_argument("--deep", action="store_true", help="also write a deep EXR <OUT>.deep.exr (R,G,B,A,Z,ZBack,id)")
    p.add_argument("--rgb-encoding", default="linear-rec709", metavar="ENC",
                   help="encoding of the results' RGB: linear-rec709 (default, Blender's scene-linear), linear-acescg, "
                        "linear-aces2065-1, linear-awg3 or linear-awg4; named in depthkey:colorEncoding and chromaticities")
    p.add_argument("--calibration", metavar="JSON", help="calibration file overriding the header and sidecar")
    p.add_argument("--preview", metavar="PNG",
                   help="also write a side-by-side preview (RGB | depth | key), .png or .jpg (a pattern for a sequence)")
    p.set_defaults(func=_cmd_process)

    p = sub.add_parser("bench", help="run the benchmarks (results in benchmarks/results/)", add_help=False,
                       description="Run the benchmarks; `depthkey bench --help` lists their options.")
    p.add_argument("bench_args", nargs=argparse.REMAINDER)
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["bench"]:  # the benchmark has its own parser; pass everything through
        args = argparse.Namespace(func=_cmd_bench, bench_args=argv[1:], debug="--debug" in argv[1:])
        if args.debug:
            args.bench_args.remove("--debug")
    else:
        args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return args.func(args)
    except DepthKeyError as exc:
        if args.debug:
            traceback.print_exc()
        print(f"depthkey: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("depthkey: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (depthkey info ... | head): stop quietly, as cat does
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that the flush at exit does not raise again
        return 141
    except Exception as exc:  # noqa: BLE001 - the CLI must never show a traceback by default
        if args.debug:
            traceback.print_exc()
        print(f"depthkey: internal error: {type(exc).__name__}: {exc} (run with --debug for details)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
