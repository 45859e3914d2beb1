"""Temporal pooling of the ToF over the frames around (depthkey.temporal, ProcessConfig.temporal)."""

import hashlib
import subprocess
import sys

import numpy as np
import OpenImageIO as oiio
import pytest

from depthkey import ParameterError, PlateError, ProcessConfig, process_file, process_sequence, write_plate
from depthkey.pipeline import temporal_neighbours
from depthkey.temporal import pool_frames

NEAR, FAR = 1.5, 3.0


# ----------------------------------------------------------------------------- pool_frames


def test_pooling_averages_the_frames_that_agree_and_keeps_what_moved():
    z = np.full((4, 5), 2.0, np.float32)
    a = np.full_like(z, 2.02)
    b = np.full_like(z, 1.98)
    b[1, 2] = 2.5  # moved in frame b: far beyond the gate (3 * sqrt(2) * 0.01 * 2 m = 8.5 cm)
    a[2, 3] = 2.08  # within the gate
    a[3, 0] = 2.09  # just beyond it
    p = pool_frames(z, [a, b], sigma_rel=0.01)
    expect = np.full_like(z, 2.0)
    expect[1, 2] = (2.0 + 2.02) / 2
    expect[2, 3] = (2.0 + 2.08 + 1.98) / 3
    expect[3, 0] = (2.0 + 1.98) / 2
    np.testing.assert_allclose(p.depth, expect, atol=1e-6)
    frames = np.full(z.shape, 3)
    frames[1, 2] = frames[3, 0] = 2
    np.testing.assert_array_equal(p.frames, frames)
    assert p.sigma_rel == 0.01
    assert p.mean_frames == pytest.approx(frames.mean())


def test_pooling_never_fills_a_hole_and_skips_invalid_neighbours():
    z = np.full((3, 3), 2.0, np.float32)
    z[0, 0] = np.nan
    a = np.full_like(z, 2.01)
    a[1, 1] = np.nan
    p = pool_frames(z, [a], sigma_rel=0.01)
    assert np.isnan(p.depth[0, 0]) and p.frames[0, 0] == 0  # invalid now: stays invalid
    assert p.depth[1, 1] == 2.0 and p.frames[1, 1] == 1  # the neighbour's hole takes no part
    assert p.depth[2, 2] == pytest.approx(2.005)


def test_confidence_is_averaged_over_the_pooled_frames():
    z = np.full((3, 3), 2.0, np.float32)
    a = np.full_like(z, 2.01)
    a[0, 1] = 2.6  # not pooled: keeps its own confidence
    c = np.full_like(z, 0.9)
    ca = np.full_like(z, 0.5)
    p = pool_frames(z, [a, np.full_like(z, 1.99)], confidence=c, neighbour_confidences=[ca, None], sigma_rel=0.01)
    assert p.confidence[1, 1] == pytest.approx(0.7)  # frames with a confidence channel only
    assert p.confidence[0, 1] == pytest.approx(0.9)
    assert pool_frames(z, [a], sigma_rel=0.01).confidence is None


def test_pooling_cuts_the_noise_by_the_square_root_of_the_frames():
    rng = np.random.default_rng(3)
    yy, xx = np.mgrid[0:60, 0:80]
    plane = (2.0 + 0.004 * xx + 0.002 * yy).astype(np.float32)  # a slanted plane
    frames = [plane * (1 + 0.01 * rng.standard_normal(plane.shape)).astype(np.float32) for _ in range(5)]
    p = pool_frames(frames[2], frames[:2] + frames[3:])
    assert p.sigma_rel == pytest.approx(0.01, rel=0.15)  # estimated from the current frame
    before = np.std((frames[2] - plane) / plane)
    after = np.std((p.depth - plane) / plane)
    assert after / before == pytest.approx(1 / np.sqrt(5), rel=0.12)
    assert p.mean_frames > 4.9


def test_pooling_refuses_bad_input_naming_it():
    z = np.full((4, 5), 2.0, np.float32)
    with pytest.raises(ParameterError, match=r"neighbour 1: expected a ToF raster of 5x4 .* found 6x4"):
        pool_frames(z, [z, np.ones((4, 6), np.float32)])
    with pytest.raises(ParameterError, match="neighbour 0: depth: expected finite metres"):
        pool_frames(z, [np.full_like(z, np.inf)])
    with pytest.raises(ParameterError, match="tolerance"):
        pool_frames(z, [z], tolerance=0)
    with pytest.raises(ParameterError, match="sigma_rel"):
        pool_frames(z, [z], sigma_rel=-1.0)
    with pytest.raises(ParameterError, match="one per neighbour"):
        pool_frames(z, [z, z], neighbour_confidences=[None])
    with pytest.raises(ParameterError, match=r"confidence: expected shape \(4, 5\)"):
        pool_frames(z, [z], confidence=np.ones((2, 2)))


# ----------------------------------------------------------------------------- pipeline


def _edge_frame(path, edge_sample, seed, *, noise=0.01, shape=(16, 9)):
    """A near slab left of sample column ``edge_sample`` (its colour edge on the ToF pixel edge)
    before a far wall; ToF noise ``noise`` relative, seeded."""
    w, h = shape
    f = 12
    W, H = w * f, h * f
    xe = edge_sample * f
    rgb = np.empty((H, W, 3), np.float32)
    rgb[:, :xe] = (0.6, 0.25, 0.1)
    rgb[:, xe:] = (0.1, 0.2, 0.45)
    rgb += np.random.default_rng(100 + seed).normal(0, 0.004, rgb.shape).astype(np.float32)
    z = np.where(np.arange(w)[None, :] < edge_sample, NEAR, FAR).astype(np.float32) * np.ones((h, 1), np.float32)
    z *= 1 + noise * np.random.default_rng(seed).standard_normal(z.shape).astype(np.float32)
    write_plate(path, np.clip(rgb, 0, None), z, rgb_half=False)
    return path


def _channel(path, name="depth.Z"):
    inp = oiio.ImageInput.open(str(path))
    try:
        spec = inp.spec()
        i = spec.channelnames.index(name)
        a = np.asarray(inp.read_image(0, 0, i, i + 1, oiio.FLOAT))[..., 0]
        return a, spec
    finally:
        inp.close()


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_static_sequence_is_quieter_with_temporal_pooling(tmp_path):
    plates = [_edge_frame(tmp_path / f"shot.{1000 + i}.exr", 8, seed=i) for i in range(5)]
    before = [_digest(p) for p in plates]
    err = {}
    for radius in (0, 2):
        out = tmp_path / f"r{radius}" / "res.####.exr"
        out.parent.mkdir()
        process_sequence(tmp_path / "shot.####.exr", out, ProcessConfig(n_segments=144, temporal=radius))
        z, spec = _channel(tmp_path / f"r{radius}" / "res.1002.exr")
        truth = np.where(np.arange(z.shape[1]) < 96, NEAR, FAR)[None, :]
        err[radius] = float(np.sqrt(np.mean(((z - truth) / truth) ** 2)))
        if radius:
            assert spec.getattribute("depthkey:temporalFrames") == "1000,1001,1003,1004"
            assert spec.getattribute("depthkey:temporalMeanFrames") == pytest.approx(5.0, abs=0.05)
            _, first = _channel(tmp_path / f"r{radius}" / "res.1000.exr")
            assert first.getattribute("depthkey:temporalFrames") == "1001,1002"  # the sequence's first frame
        else:
            assert spec.getattribute("depthkey:temporalFrames") is None
    assert err[2] < 0.7 * err[0]  # 5 frames: the noise of a superpixel's votes falls by ~sqrt(5)
    assert [_digest(p) for p in plates] == before  # no input is modified


def test_what_moves_keeps_its_own_frame(tmp_path):
    # the slab's edge moves 3 ToF samples a frame: the pooled middle frame has its own edge,
    # no ghost of the frames around and no depth in between
    for i, edge in enumerate((5, 8, 11)):
        _edge_frame(tmp_path / f"shot.{1000 + i}.exr", edge, seed=i, noise=0.005)
    process_file(tmp_path / "shot.1001.exr", tmp_path / "own.exr", ProcessConfig(n_segments=144))
    process_file(tmp_path / "shot.1001.exr", tmp_path / "pooled.exr", ProcessConfig(n_segments=144, temporal=1))
    own, _ = _channel(tmp_path / "own.exr")
    pooled, spec = _channel(tmp_path / "pooled.exr")
    assert spec.getattribute("depthkey:temporalFrames") == "1000,1002"  # found by the file name
    x = np.arange(pooled.shape[1])
    np.testing.assert_allclose(pooled[:, x < 96], NEAR, atol=0.05)
    np.testing.assert_allclose(pooled[:, x >= 96], FAR, atol=0.1)
    assert np.abs(pooled - own).max() < 0.1  # only the noise differs


def test_temporal_pooling_needs_one_sensor_raster(tmp_path):
    _edge_frame(tmp_path / "shot.1000.exr", 8, seed=0)
    _edge_frame(tmp_path / "shot.1001.exr", 8, seed=1)
    _edge_frame(tmp_path / "shot.1002.exr", 4, seed=2, shape=(8, 9))
    with pytest.raises(PlateError, match=r"shot\.1002\.exr: its ToF raster is 8x9, .*shot\.1001\.exr's is 16x9"):
        process_file(tmp_path / "shot.1001.exr", tmp_path / "out.exr", ProcessConfig(n_segments=144, temporal=1))
    assert list(tmp_path.glob("out*")) == []  # nothing left behind


def test_temporal_neighbours_by_frame_number(tmp_path):
    for f in (998, 999, 1000, 1002):
        (tmp_path / f"a.{f:04d}.exr").write_bytes(b"")
    assert temporal_neighbours(tmp_path / "a.1000.exr", 2) == [(999, str(tmp_path / "a.0999.exr")),
                                                             (998, str(tmp_path / "a.0998.exr")),
                                                             (1002, str(tmp_path / "a.1002.exr"))]
    assert temporal_neighbours(tmp_path / "a.1000.exr", 0) == []
    assert temporal_neighbours(tmp_path / "plate.exr", 2) == []


def test_a_single_plate_without_neighbours_says_so(tmp_path):
    _edge_frame(tmp_path / "plate.exr", 8, seed=0)
    process_file(tmp_path / "plate.exr", tmp_path / "out.exr", ProcessConfig(n_segments=144, temporal=1))
    _, spec = _channel(tmp_path / "out.exr")
    assert spec.getattribute("depthkey:temporalFrames") == "none"
    assert spec.getattribute("depthkey:temporalMeanFrames") is None


@pytest.mark.parametrize("field,value", [("temporal", -1), ("temporal", 9), ("temporal", 1.5), ("temporal", True),
                                         ("temporal_tolerance", 0), ("temporal_tolerance", float("nan"))])
def test_bad_temporal_settings_are_refused(field, value):
    with pytest.raises(ParameterError, match=field):
        ProcessConfig(**{field: value}).validate()


def test_cli_temporal_and_info(tmp_path):
    for i in range(3):
        _edge_frame(tmp_path / f"shot.{1000 + i}.exr", 8, seed=i)

    def run(*args):
        return subprocess.run([sys.executable, "-m", "depthkey", *map(str, args)], capture_output=True, text=True)

    r = run("process", tmp_path / "shot.####.exr", "-o", tmp_path / "out.####.exr", "--temporal", "1",
            "--temporal-tolerance", "2.5", "--superpixels", "144")
    assert r.returncode == 0, r.stderr
    r = run("info", tmp_path / "out.1001.exr")
    assert r.returncode == 0, r.stderr
    assert "temporal:     ToF pooled with frames 1000, 1002" in r.stdout
    for bad, what in (("9", "from 0 to 8, found 9"), ("x", "found 'x'")):
        r = run("process", tmp_path / "shot.1001.exr", "-o", tmp_path / "bad.exr", "--temporal", bad)
        assert r.returncode == 2 and what in r.stderr and "Traceback" not in r.stderr
    r = run("process", tmp_path / "shot.1001.exr", "-o", tmp_path / "bad.exr", "--temporal-tolerance", "0")
    assert r.returncode == 2 and "expected a number > 0" in r.stderr
    assert not (tmp_path / "bad.exr").exists()


def test_process_plate_pools_and_keeps_the_frames_own_noise_for_the_tolerances(tmp_path):
    from depthkey import process_plate, read_plate
    from depthkey.facets import estimate_noise
    from depthkey.upscale import upscale

    plates = [read_plate(_edge_frame(tmp_path / f"s.{1000 + i}.exr", 8, seed=i)) for i in range(3)]
    cfg = ProcessConfig(n_segments=144)
    res = process_plate(plates[1], cfg, neighbours=[plates[0], plates[2]])
    pool = pool_frames(plates[1].depth, [plates[0].depth, plates[2].depth])
    assert res.temporal.sigma_rel == estimate_noise(plates[1].depth)
    np.testing.assert_array_equal(res.temporal.depth, pool.depth)
    # the upscaler gets the pooled depth with the single frame's noise (coaxial plate: grid = ToF)
    want = upscale(plates[1].rgb, pool.depth, method="superpixel", n_segments=144, sigma_rel=pool.sigma_rel)
    np.testing.assert_array_equal(res.depth, want)
    assert process_plate(plates[1], cfg).temporal is None
    np.testing.assert_array_equal(plates[1].depth, read_plate(tmp_path / "s.1001.exr").depth)  # not modified


def test_neighbours_whose_header_frames_do_not_step_are_left_out(tmp_path):
    # version numbers are no frames: v1 and v3 around v2 all say frame 1001 in their headers
    from depthkey import read_plate

    for v in (1, 2, 3):
        p = read_plate(_edge_frame(tmp_path / f"shot_v{v}.exr", 8, seed=v))
        write_plate(tmp_path / f"shot_v{v}.exr", p.rgb, p.depth, frame=1001, rgb_half=False)
    process_file(tmp_path / "shot_v2.exr", tmp_path / "out.exr", ProcessConfig(n_segments=144, temporal=1))
    _, spec = _channel(tmp_path / "out.exr")
    assert spec.getattribute("depthkey:temporalFrames") == "none"
    # frames that say so are pooled
    for f in (1000, 1001, 1002):
        p = read_plate(_edge_frame(tmp_path / f"take.{f}.exr", 8, seed=f))
        write_plate(tmp_path / f"take.{f}.exr", p.rgb, p.depth, frame=f, rgb_half=False)
    process_file(tmp_path / "take.1001.exr", tmp_path / "out2.exr", ProcessConfig(n_segments=144, temporal=1))
    _, spec = _channel(tmp_path / "out2.exr")
    assert spec.getattribute("depthkey:temporalFrames") == "1000,1002"


def test_plate_window_reads_each_plate_once_while_it_is_near(tmp_path):
    from depthkey.pipeline import PlateWindow

    paths = [str(_edge_frame(tmp_path / f"shot.{1000 + i}.exr", 8, seed=i)) for i in range(4)]
    window = PlateWindow(1)
    read = window.centred(paths[1])
    plates = [read(p) for p in paths[:3]]
    assert len(window) == 3 and read(paths[0]) is plates[0]  # read once, then kept
    read = window.centred(paths[2])  # 1000 is out of the window now
    assert len(window) == 2 and read(paths[2]) is plates[2]
    # 1001 is behind the centre: only a neighbour from now on, its ToF kept, its RGB let go
    behind = read(paths[1])
    np.testing.assert_array_equal(behind.depth, plates[1].depth)
    assert behind.rgb.size == 0 and behind.path == plates[1].path and behind.frame == plates[1].frame
    assert read(paths[3]).depth.shape == plates[0].depth.shape and len(window) == 3
    read = window.centred(paths[1])  # asked for as a centre again: read whole again
    assert read(paths[1]).rgb.shape == plates[1].rgb.shape


def test_the_cli_bounds_the_radius_as_the_config_does():
    from depthkey import cli, pipeline

    assert cli.MAX_TEMPORAL == pipeline.MAX_TEMPORAL


def test_a_broken_neighbour_is_named_with_why_it_was_read(tmp_path):
    for i in range(3):
        _edge_frame(tmp_path / f"shot.{1000 + i}.exr", 8, seed=i)
    data = (tmp_path / "shot.1002.exr").read_bytes()
    (tmp_path / "shot.1002.exr").write_bytes(data[: len(data) // 2])
    with pytest.raises(PlateError, match=r"^frame 1002, read to pool the ToF \(temporal=1\): .*shot\.1002\.exr: "):
        process_file(tmp_path / "shot.1001.exr", tmp_path / "out.exr", ProcessConfig(n_segments=144, temporal=1))
    assert not (tmp_path / "out.exr").exists()
    process_file(tmp_path / "shot.1001.exr", tmp_path / "out.exr", ProcessConfig(n_segments=144))  # without: fine


def test_the_pooling_is_reachable_from_the_package():
    r = subprocess.run([sys.executable, "-c", "import depthkey; print(depthkey.temporal.pool_frames.__name__)"],
                       capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.strip() == "pool_frames", r.stderr
