"""The node-group specs of nodes/ as data: valid, equal to the core's keys, documented (no bpy needed)."""

from __future__ import annotations

import copy
import subprocess
import sys

import numpy as np
import pytest

from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "samples" / "studio.1001.exr"

sys.path.insert(0, str(REPO / "nodes"))
import validate  # noqa: E402

sys.path.remove(str(REPO / "nodes"))

import depthkey  # noqa: E402


@pytest.fixture(scope="module")
def specs():
    return validate.load_specs(REPO / "nodes")


def test_specs_validate(specs):
    assert set(specs) == {"depth_key", "depth_layers", "holdout_over", "object_key"}
    for spec in specs.values():
        assert spec["format"] == validate.FORMAT and spec["format_version"] == validate.FORMAT_VERSION


@pytest.mark.parametrize("near, far, softness, invert", [(1.2, 2.05, 0.0, 0), (1.0, 2.0, 0.3, 0), (1.5, 1.6, 0.05, 1)])
def test_depth_key_spec_is_the_core_key(specs, near, far, softness, invert):
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.5, 3.5, (40, 50)).astype(np.float32)
    depth[:3] = np.nan
    got = validate.evaluate(specs["depth_key"], {"Depth": depth, "Near": near, "Far": far, "Softness": softness,
                                                 "Invert": float(invert)})["Key"]
    want = depthkey.key_depth(depth, near=near, far=far, softness=softness, invert=bool(invert))
    assert np.abs(got - want).max() < 1e-5
    front = validate.evaluate(specs["depth_layers"], {"Depth": depth, "Insert Depth": far, "Softness": softness})
    assert np.abs(front["Front"] - depthkey.key_depth(depth, near=0.0, far=far, softness=softness)).max() < 1e-5
    assert np.allclose(front["Back"], 1 - front["Front"])


def test_holdout_over_and_object_key_specs(specs):
    bg = np.full((2, 2, 4), [0.2, 0.3, 0.4, 1.0], np.float32)
    fg = np.zeros((2, 2, 4), np.float32)
    fg[0] = [0.8, 0.1, 0.05, 1.0]
    hold = np.array([[0.0, 1.0], [0.0, 1.0]], np.float32)
    out = validate.evaluate(specs["holdout_over"], {"Background": bg, "Foreground": fg, "Holdout": hold})["Image"]
    assert np.allclose(out[0, 0], fg[0, 0]) and np.allclose(out[0, 1], bg[0, 1]) and np.allclose(out[1], bg[1])
    ids = np.array([[3, 7], [-1, 7]], np.float32)
    assert np.array_equal(validate.evaluate(specs["object_key"], {"Object ID": ids, "ID": 7.0})["Matte"],
                          (ids == 7).astype(np.float32))


def _broken(specs, change):
    spec = copy.deepcopy(specs["depth_key"])
    change(spec)
    return spec


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda s: s.update(format="other"), "format must be"),
        (lambda s: s.update(format_version=9), "format_version 9 is not supported"),
        (lambda s: s["inputs"][1].update(default=-1.0), "outside"),
        (lambda s: s["inputs"][1].pop("description"), "needs a description"),
        (lambda s: s["nodes"][0].update(operation="LOG"), "operation must be one of"),
        (lambda s: s["nodes"][0].update(kind="blur"), "kind must be one of"),
        (lambda s: s["links"].append(["input.Depth", "nowhere.A"]), "unknown node"),
        (lambda s: s["links"].append(["input.Near", "depth.B"]), "linked twice"),
        (lambda s: s["links"].append(["result.Value", "depth.A"]), "also has a value"),
        (lambda s: s["links"].append(["input.Depth", "soft_width.C"]), "has no input 'C'"),
        (lambda s: s["links"].remove(["result.Value", "output.Key"]), "not linked"),
        (lambda s: (s["nodes"][0]["values"].pop("A"), s["links"].append(["result.Value", "depth.A"])), "cycle"),
    ],
)
def test_validator_rejects(specs, change, message):
    with pytest.raises(validate.SpecError, match=message):
        validate.validate(_broken(specs, change))


def test_docs_are_generated_from_the_specs():
    proc = subprocess.run([sys.executable, str(REPO / "nodes" / "make_docs.py"), "--check"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
