"""The committed models: both follow the contract and stay within their size budgets; the
fixture is remade from scratch by its recipe (the demo too, opt in: SEMGRID_REGENERATE_DEMO=1,
about an hour on 2 cores)."""

import os

import numpy as np
import pytest

from conftest import REPO, semgrid_bin
from semgrid_train import recipes
from semgrid_train.contract import check_file
from semgrid_train.predict import logits, open_model

MODELS = REPO / "models"


@pytest.mark.parametrize("name,limit,version", [("demo-m3l-ido.onnx", 8_000_000, "2"),
                                                ("demo-m3l-ido-v1.onnx", 8_000_000, "1"),
                                                ("fixture-m3l-ido.onnx", 1_000_000, "1"),
                                                ("fixture-m3l-ido-v2.onnx", 1_000_000, "2")])
def test_committed_model_follows_the_contract(name, limit, version):
    path = MODELS / name
    c = check_file(path)
    assert c.backbone == "m3l" and c.channels == 5 and c.version == version
    assert path.stat().st_size <= limit
    assert c.training["iterations"] > 0 and "seed" in c.training and "tool_versions" in c.training


def fixed_layers():
    """A deterministic layers batch: two scans' worth of plausible values with NaN holes."""
    rng = np.random.default_rng(42)
    x = np.full((2, 5, 501, 1001), np.nan, np.float32)
    hit = rng.random((2, 501, 1001)) < 0.1
    x[:, 0][hit] = rng.random(hit.sum())
    x[:, 1][hit] = rng.normal(-1.5, 0.5, hit.sum())
    x[:, 2][hit] = x[:, 1][hit] + rng.random(hit.sum())
    x[:, 3] = rng.integers(0, 60, (2, 501, 1001))
    x[:, 4] = np.where(x[:, 3] > 0, rng.normal(-1.0, 0.4, (2, 501, 1001)), np.nan)
    return x


def compare_with_committed(remade, committed):
    s1, c1 = open_model(committed)
    s2, c2 = open_model(remade)
    assert c1.inputs == c2.inputs and c1.normalisation == c2.normalisation
    x = fixed_layers()
    a, b = logits(s1, c1, x), logits(s2, c2, x)
    assert np.abs(a - b).max() <= 1e-4
    assert (a.argmax(1) == b.argmax(1)).mean() >= 0.999


@pytest.mark.parametrize("v1,v2", [("fixture-m3l-ido.onnx", "fixture-m3l-ido-v2.onnx"),
                                   ("demo-m3l-ido-v1.onnx", "demo-m3l-ido.onnx")])
def test_the_v2_files_are_the_upgrades_of_the_v1_files(v1, v2):
    import onnx

    from semgrid_train.upgrade import upgrade_model

    made = upgrade_model(onnx.load(str(MODELS / v1))).SerializeToString()
    assert made == (MODELS / v2).read_bytes(), f"{v2}: remake it with upgrade from {v1}"


def test_fixture_is_remade_from_scratch(tmp_path):
    remade = recipes.make("fixture", tmp_path / "work", tmp_path / "models", semgrid_bin())
    compare_with_committed(remade, MODELS / "fixture-m3l-ido.onnx")


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("SEMGRID_REGENERATE_DEMO") != "1",
                    reason="trains for about an hour: set SEMGRID_REGENERATE_DEMO=1 to run it")
def test_demo_is_remade_from_scratch(tmp_path):
    remade = recipes.make("demo", tmp_path / "work", tmp_path / "models", semgrid_bin())
    compare_with_committed(remade, MODELS / "demo-m3l-ido.onnx")
