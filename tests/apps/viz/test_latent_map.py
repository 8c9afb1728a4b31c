"""The latent map: windows every 10 frames, their codes from the prior's encoder (shape, determinism,
the right frames), the UMAP projection (reproducible, tiny inputs), the offline HTML with one trace per
motion in time order, and the PNG with one colour per motion."""

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image

from nemf_apps.viz import latent_map as lm
from tests.data.corpus import walker


@pytest.fixture(scope="module")
def model(tiny_checkpoint):
    from nemf_core.model.checkpoint import load_checkpoint

    return load_checkpoint(tiny_checkpoint, parts=("prior",))


@pytest.mark.parametrize(
    "frames, starts",
    [
        (200, [0, 10, 20, 30, 40, 50, 60, 70]),  # 200 - 128 = 72: the last start that fits is 70
        (138, [0, 10]),
        (137, [0]),
        (128, [0]),
        (60, [0]),  # shorter than a clip: one (padded) window
    ],
)
def test_windows_start_every_10_frames_and_fit_in_the_motion(frames, starts):
    assert lm.window_starts(frames, 128) == starts


def test_window_hop_is_the_supplements_10_frames():
    assert lm.WINDOW_HOP == 10
    assert lm.window_starts(300, 128, hop=25) == [0, 25, 50, 75, 100, 125, 150]


@pytest.mark.parametrize("code, width", [("local", "z_local"), ("global", "z_global"), ("both", None)])
def test_each_window_has_one_code_of_the_chosen_size(model, code, width):
    item = lm.encode_windows(model, walker(200, seed=1), "walk", code=code)
    size = getattr(model.config, width) if width else model.config.z_local + model.config.z_global
    assert item.latents.shape == (8, size)
    assert item.starts.tolist() == lm.window_starts(200, model.clip_length)
    assert np.isfinite(item.latents).all()


def test_codes_are_deterministic(model):
    a = lm.encode_windows(model, walker(180, seed=2), "walk")
    b = lm.encode_windows(model, walker(180, seed=2), "walk")
    np.testing.assert_array_equal(a.latents, b.latents)


def test_a_windows_code_is_the_code_of_those_frames_alone(model):
    motion = walker(200, seed=3)
    item = lm.encode_windows(model, motion, "walk", batch=3)  # batches of 3: the split must not matter
    alone = lm.encode_windows(model, motion.frames(30, 30 + model.clip_length), "window")
    assert alone.starts.tolist() == [0]
    np.testing.assert_allclose(item.latents[3], alone.latents[0], atol=1e-5)
    assert not np.allclose(item.latents[2], alone.latents[0], atol=1e-3)


def test_a_motion_shorter_than_a_clip_gives_one_padded_window(model):
    item = lm.encode_windows(model, walker(60, seed=4), "short")
    assert item.starts.tolist() == [0]
    assert item.latents.shape == (1, model.config.z_local)


def test_an_unknown_code_is_refused():
    with pytest.raises(ValueError, match="--code"):
        lm.check_code("z")


def _clusters(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.normal(size=(n, 16)) + 5 * k for k in range(2)]


PROJECT = """
import json, sys
import numpy as np
from nemf_apps.viz.latent_map import project_3d

rng = np.random.default_rng(0)
two = [rng.normal(size=(8, 16)) + 5 * k for k in range(2)]
a, b = project_3d(two, seed=0), project_3d(two, seed=0)
(five,) = project_3d([rng.normal(size=(5, 16))])
json.dump({"shapes": [p.shape for p in a], "same": all(np.array_equal(p, q) for p, q in zip(a, b)),
           "five": five.shape, "finite": bool(np.isfinite(five).all())}, sys.stdout)
"""


def _project_in_subprocess(jit: bool) -> dict:
    """Run ``PROJECT`` in a fresh interpreter; without ``jit`` numba runs UMAP's kernels as Python,
    which on 16 points takes seconds where compiling them takes 20-30 s."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", **({} if jit else {"NUMBA_DISABLE_JIT": "1"})}
    out = subprocess.run(
        [sys.executable, "-W", "ignore", "-c", PROJECT], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout)


def _check_projection(result: dict) -> None:
    assert result["shapes"] == [[8, 3], [8, 3]]  # one (N_i, 3) array per motion, in order
    assert result["same"]  # the fixed random state gives the same map
    assert result["five"] == [5, 3] and result["finite"]  # n_neighbors cut to 4


@pytest.mark.slow  # UMAP's kernels run as Python here: slow without the compiler, and more so with it
def test_the_umap_projection_is_3d_per_motion_and_reproducible():
    _check_projection(_project_in_subprocess(jit=False))


@pytest.mark.slow
def test_the_compiled_umap_projection_is_3d_per_motion_and_reproducible():
    _check_projection(_project_in_subprocess(jit=True))


@pytest.mark.parametrize("n", [1, 2, 3])
def test_fewer_than_four_windows_map_by_pca(n):
    x = np.random.default_rng(1).normal(size=(n, 16))
    (p,) = lm.project_3d([x])
    assert p.shape == (n, 3) and np.isfinite(p).all()
    assert np.allclose(p.mean(axis=0), 0)  # centred principal components


def _items(counts=(5, 4)) -> tuple[list[lm.MotionLatents], list[np.ndarray]]:
    items = [
        lm.MotionLatents(f"motion{k}", np.arange(n) * 10, np.zeros((n, 4), np.float32), 30.0)
        for k, n in enumerate(counts)
    ]
    t = [np.linspace(0, 1, n) for n in counts]
    points = [np.stack([s + k, np.sin(3 * s), np.cos(3 * s)], axis=1) for k, s in enumerate(t)]
    return items, points


def _plotly_traces(html: str) -> list[dict]:
    """The data array of the figure's ``Plotly.newPlot(id, data, layout, config)`` call."""
    decoder = json.JSONDecoder()
    at = html.rindex("Plotly.newPlot(") + len("Plotly.newPlot(")  # the last: the first ones are plotly.js
    _, end = decoder.raw_decode(html, html.index('"', at))  # the div id
    traces, _ = decoder.raw_decode(html, html.index("[", end))
    return traces


def test_the_html_has_one_trace_per_motion_with_windows_in_time_order(tmp_path):
    items, points = _items()
    path = lm.write_html(lm.latent_figure(items, points), tmp_path / "map.html")
    traces = _plotly_traces(path.read_text())
    assert [t["name"] for t in traces] == ["motion0", "motion1"]
    for t, item, p in zip(traces, items, points):
        assert t["type"] == "scatter3d" and t["mode"] == "lines+markers"
        np.testing.assert_allclose(np.c_[t["x"], t["y"], t["z"]], p)
        assert t["text"] == [f"{item.name}<br>start frame {s} ({s / 30:.2f} s)" for s in item.starts]


def test_the_html_works_offline(tmp_path):
    items, points = _items()
    html = lm.write_html(lm.latent_figure(items, points), tmp_path / "map.html").read_text()
    assert re.findall(r"<script[^>]*\bsrc=", html) == []  # no script is fetched, from anywhere
    assert len(html) > 1_000_000 and "plotly.js v" in html  # plotly.js itself is inline


def test_the_png_shows_each_motion_in_its_own_colour(tmp_path):
    items, points = _items()
    path = lm.write_png(items, points, tmp_path / "map.png")
    rgb = np.asarray(Image.open(path).convert("RGB"), dtype=float) / 255
    assert rgb.std() > 0.05  # not blank
    for colour in ("C0", "C1"):
        near = np.abs(rgb - to_rgb(colour)).max(axis=-1) < 0.05
        assert near.sum() > 50, colour
    assert (np.abs(rgb - to_rgb("C2")).max(axis=-1) < 0.05).sum() == 0  # two motions, two colours


def test_repeated_file_names_get_distinct_labels(tmp_path):
    paths = [tmp_path / "a" / "walk.bvh", tmp_path / "b" / "walk.bvh", tmp_path / "run.json"]
    assert lm.unique_names(paths) == ["walk", "walk#2", "run"]
