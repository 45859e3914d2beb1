"""The check-capture statistics of benchmarks/bench_superpixel_upscale.py, on known answers."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_superpixel_upscale.py"


@pytest.fixture(scope="module")
def bsu():
    spec = importlib.util.spec_from_file_location("bench_superpixel_upscale", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_paired_difference_mean_and_standard_error(bsu):
    names = ["a-s1", "a-s2", "b-s1", "b-s2"]
    rows = {"x": {n: (v,) for n, v in zip(names, [1.0, 2.0, 5.0, float("nan")])},
            "y": {n: (v,) for n, v in zip(names, [0.0, 0.0, 2.0, 1.0])}}
    mean, se = bsu.paired(rows, "x", "y", names, 0)
    # differences 1, 2, 3 (the NaN capture left out): mean 2, sample std 1, se 1 / sqrt(3)
    assert mean == pytest.approx(2.0)
    assert se == pytest.approx(1.0 / math.sqrt(3.0))
    mean, se = bsu.paired(rows, "x", "y", names[:1], 0)
    assert mean == pytest.approx(1.0) and np.isnan(se)


def test_geometry_strips_only_a_seed_suffix(bsu):
    assert bsu.geometry("art-sim-x8-s21") == "art-sim-x8"
    assert bsu.geometry("sample-studio-s3") == "sample-studio"
    assert bsu.geometry("sample-studio") == "sample-studio"
    assert bsu.geometry("books-sim-x16") == "books-sim-x16"


def test_check_section_names_the_best_comparison_and_the_unmet_bar(bsu):
    names = [f"{g}-s{k}" for g in ("sample-studio", "art-sim-x8") for k in (21, 22)]
    # columns: nadec, rmse, rmse_smooth, flying, seconds, orphan, key error
    def row(nadec, smooth, orphan=0.0, key=0.001):
        return (nadec, 0.03, smooth, 0.1, 0.1, orphan, key)
    rows = {
        "bicubic": {n: row(0.010, 0.030, 0.1) for n in names},
        "gf2": {n: row(0.004, 0.020, 0.1) for n in names},
        "default": {n: row(0.005, 0.010) for n in names},
        "preview": {n: row(0.0055, 0.011) for n in names},
    }
    md = bsu.check_section(rows, names, ["bicubic", "gf2"], [21, 22])
    assert "| NADEC >= 60 % below bicubic | 0.500 % vs 1.000 %: 50 % below" in md
    assert "**not met**" in md.split("\n")[6]  # 50 % below is short of 60 %
    assert "best comparison `gf2` 0.400 % (default - gf2 +0.100 +- 0.000 points)" in md
    assert "| preview NADEC within 20 % of full | 0.550 % vs 0.500 % (+10 %" in md
    assert "| sample-studio | art-sim-x8 |" in md.replace("| method | ", "| ")
