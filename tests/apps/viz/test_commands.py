"""``nemf latent-map`` and ``nemf plot``: the files they write, and bad requests refused with one
``error:`` line and exit status 2."""

import json
from pathlib import Path

import pytest
from PIL import Image
from typer.testing import CliRunner

from nemf_apps.cli import app
from nemf_core.io import bvh
from tests.data.corpus import walker

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"
runner = CliRunner()


@pytest.fixture(scope="module")
def walks(tmp_path_factory) -> list[Path]:
    """Two synthetic walks as BVH files in centimetres, in the raw Bandai layout (with joint_Root)."""
    folder = tmp_path_factory.mktemp("walks")
    paths = []
    for seed, frames in ((1, 140), (2, 100)):  # 2 + 1 windows: mapped without UMAP (see test_latent_map)
        path = folder / f"walk_{seed}.bvh"
        bvh.save(walker(frames, seed=seed), path)
        paths.append(path)
    return paths


def _refused(args: list[str]) -> str:
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    return lines[0]


def test_latent_map_writes_the_html_and_the_png_beside_it(walks, tiny_checkpoint, tmp_path):
    out = tmp_path / "map.html"
    result = runner.invoke(
        app, ["latent-map", *map(str, walks), "--out", str(out), "--checkpoint", str(tiny_checkpoint)]
    )
    assert result.exit_code == 0, result.output
    assert "2 motions, 3 windows" in result.stdout  # 140 frames: starts 0 and 10; 100: one padded window
    assert out.stat().st_size > 1_000_000 and '"name":"walk_1"' in out.read_text()
    with Image.open(tmp_path / "map.png") as png:
        assert png.size[0] > 300


def test_latent_map_refuses_an_output_that_is_not_html(walks):
    assert "--out" in _refused(["latent-map", str(walks[0]), "--out", "map.png"])


def test_latent_map_refuses_an_unknown_code(walks):
    assert "--code" in _refused(["latent-map", str(walks[0]), "--out", "map.html", "--code", "zz"])


def test_plot_writes_a_filmstrip_and_a_gif(walks, tmp_path):
    film, gif = tmp_path / "film.png", tmp_path / "clip.gif"
    args = ["plot", str(walks[1]), "--out", str(film), "--gif", str(gif), "--keys", "0,50", "--poses", "5"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "100 frames, 2 keys" in result.stdout and "(50 frames)" in result.stdout
    with Image.open(film) as png, Image.open(gif) as clip:
        assert png.size[0] > 300 and clip.n_frames == 50


def test_plot_of_a_keyframe_document_marks_its_keys(tmp_path):
    film = tmp_path / "keys.png"
    result = runner.invoke(app, ["plot", str(EXAMPLES / "keyframes_walk.json"), "--out", str(film)])
    assert result.exit_code == 0, result.output
    frames = [k["frame"] for k in json.loads((EXAMPLES / "keyframes_walk.json").read_text())["keyframes"]]
    assert f"{len(frames)} keys" in result.stdout and film.is_file()


def test_plot_refuses_mp4_without_ffmpeg(walks, monkeypatch):
    import nemf_apps.viz.filmstrip as fs

    monkeypatch.setattr(fs.shutil, "which", lambda name: None)
    assert "ffmpeg" in _refused(["plot", str(walks[0]), "--mp4", "clip.mp4"])


def test_plot_needs_something_to_write(walks):
    assert "nothing to write" in _refused(["plot", str(walks[0])])


def test_latent_map_reads_json_and_bvh_with_the_bundled_model(tmp_path):
    out = tmp_path / "examples.html"
    args = ["latent-map", str(EXAMPLES / "motion_a.json"), str(EXAMPLES / "motion_b.bvh"), "--out", str(out)]
    result = runner.invoke(app, [*args, "--png", str(tmp_path / "other.png"), "--code", "both"])
    assert result.exit_code == 0, result.output
    assert "2 motions, 2 windows" in result.stdout  # each shorter than a clip: one padded window
    assert (tmp_path / "other.png").is_file() and not (tmp_path / "examples.png").exists()
