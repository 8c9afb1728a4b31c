"""The task commands on other rigs (``--rig``, ``sample --target-rig``, keyframes with their own skeleton),
the output conventions (``--out-units``, ``--out-up-axis``, ``--rotation-format``) and ``nemf rigs``, on
the bundled model (the stock rigs are built from its 21-joint skeleton; the tiny test checkpoint's has 11)
and the stock CMU rig."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from nemf_apps.cli import app
from nemf_core.io import bvh, json_motion, load_motion
from nemf_core.io import keyframes as keyframes_io
from nemf_core.motion.axes import axis_change
from nemf_core.motion.motion import Motion
from nemf_core.rig.stock import stock_skeleton

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"
runner = CliRunner()


@pytest.fixture(scope="module")
def checkpoint():
    from nemf_core.model.checkpoint import DEFAULT_CHECKPOINT

    return DEFAULT_CHECKPOINT


@pytest.fixture(scope="module")
def model(checkpoint):
    from nemf_core.model.checkpoint import load_checkpoint

    return load_checkpoint(checkpoint)


@pytest.fixture(scope="module")
def cmu(model) -> Motion:
    """The example motion's first 40 frames on the stock CMU rig (centimetres, Y up)."""
    from nemf_core.tasks.rigs import binding

    on_model = load_motion(EXAMPLES / "motion_a.json", skeleton=model.skeleton).frames(0, 40)
    return binding(model, stock_skeleton(model.skeleton, "cmu")).from_model(on_model)


@pytest.fixture(scope="module")
def cmu_bvh(cmu, tmp_path_factory):
    path = tmp_path_factory.mktemp("cmu") / "walk.bvh"
    bvh.save(cmu, path)
    return path


def _ok(args: list[str]):
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return result


def _failed(args: list[str], code: int = 2) -> str:
    """The one stderr line of a command that must fail with ``code``."""
    result = runner.invoke(app, args)
    assert result.exit_code == code, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    return lines[0]


def test_reconstruct_on_a_cmu_rig_comes_back_on_it(checkpoint, cmu, cmu_bvh, tmp_path):
    out = tmp_path / "out.bvh"
    _ok(
        ["reconstruct", str(cmu_bvh), str(out), "--rig", "auto", "--iterations", "1"]
        + ["--checkpoint", str(checkpoint)]
    )
    back = bvh.load(out)
    assert back.skeleton.names == cmu.skeleton.names and back.num_frames == cmu.num_frames
    np.testing.assert_allclose(back.skeleton.offsets, cmu.skeleton.offsets, atol=1e-4)


def test_a_preset_that_does_not_fit_the_rig_fails_with_the_rig_map_message(checkpoint, cmu_bvh, tmp_path):
    """LaFAN1 names the toes LeftToe and the chest Spine2, which the CMU rig lacks. (Mixamo fits a CMU
    rig: its chest falls back to Spine1.)"""
    line = _failed(
        ["reconstruct", str(cmu_bvh), str(tmp_path / "o.bvh"), "--rig", "lafan1", "--iterations", "0"]
        + ["--checkpoint", str(checkpoint)]
    )
    assert line == (
        "error: no user joint found for the model's Chest, Toes_L, Toes_R; closest preset: 'lafan1'; "
        'pass a rig map, a JSON object model joint -> user joint: {"Hips": "<your root joint>", "Spine": "...", ...}'
    )
    assert not (tmp_path / "o.bvh").exists()
    mixamo = tmp_path / "mixamo.bvh"
    _ok(["reconstruct", str(cmu_bvh), str(mixamo), "--rig", "mixamo", "--iterations", "0"])
    assert bvh.load(mixamo).skeleton.names == bvh.load(cmu_bvh).skeleton.names


def test_a_rig_map_file_maps_a_renamed_rig(checkpoint, model, cmu, tmp_path):
    """A CMU rig whose hips and left knee were renamed out of every preset: a map naming only those two
    completes what the presets find."""
    renamed = {"Hips": "pelvis_main", "LeftLeg": "knee_left"}
    sk = cmu.skeleton.replace(names=tuple(renamed.get(n, n) for n in cmu.skeleton.names))
    src = tmp_path / "renamed.bvh"
    bvh.save(cmu.replace(skeleton=sk), src)
    args = ["reconstruct", str(src), str(tmp_path / "out.bvh"), "--iterations", "0"]
    args += ["--checkpoint", str(checkpoint)]
    assert "no user joint found for the model's Hips, LowerLeg_L" in _failed(args)
    rig_map = tmp_path / "map.json"
    rig_map.write_text(json.dumps({"Hips": "pelvis_main", "LowerLeg_L": "knee_left"}))
    _ok([*args, "--rig", str(rig_map)])
    assert bvh.load(tmp_path / "out.bvh").skeleton.names == sk.names


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        (
            "--rig",
            "blender",
            "error: --rig: unknown rig 'blender'; use auto, a preset (model, mixamo, unreal",
        ),
        ("--rig", "missing.json", "error: --rig: rig map file 'missing.json' not found"),
        ("--out-units", "km", "error: --out-units: unknown length unit 'km'; use one of m, cm, mm, in, ft"),
        ("--out-up-axis", "x", "error: --out-up-axis: must be y or z, got 'x'"),
        ("--rotation-format", "axis_angle", "error: --rotation-format: unknown rotation format 'axis_angle'"),
    ],
)
def test_bad_rig_and_output_options_are_refused_before_the_model_loads(monkeypatch, option, value, message):
    import nemf_core.model.checkpoint

    def refuse(*args, **kwargs):
        raise AssertionError("the command loaded a model")

    monkeypatch.setattr(nemf_core.model.checkpoint, "load_checkpoint", refuse)
    assert _failed(["reconstruct", str(EXAMPLES / "motion_a.bvh"), "out.bvh", option, value]).startswith(
        message
    )


def test_a_malformed_rig_map_file_is_refused_naming_it(tmp_path, cmu_bvh):
    bad = tmp_path / "map.json"
    bad.write_text('{"Hips": 3}')
    line = _failed(["reconstruct", str(cmu_bvh), str(tmp_path / "o.bvh"), "--rig", str(bad)])
    assert str(bad) in line and "Hips" in line


def test_rigs_lists_the_presets():
    from nemf_core.rig import PRESETS

    lines = _ok(["rigs"]).stdout.strip().splitlines()
    assert [line.split()[0] for line in lines] == list(PRESETS)
    assert lines[3].split(None, 1)[1] == PRESETS["cmu"].description


def test_the_presets_named_in_the_rig_help_are_the_libraries():
    from nemf_apps.cli.rig_options import PRESET_NAMES
    from nemf_core.rig import PRESETS

    assert PRESET_NAMES.split(", ") == list(PRESETS)


def test_rigs_of_a_file_says_its_preset_and_prints_the_map(checkpoint, model, cmu_bvh, tmp_path):
    out = _ok(["rigs", str(cmu_bvh), "--checkpoint", str(checkpoint)]).stdout
    first, rest = out.split("\n", 1)
    assert first == f"{cmu_bvh}: cmu (21 of 31 joints mapped)"
    joints = json.loads(rest)
    assert list(joints) == list(model.skeleton.names)
    assert joints["Chest"] == "Spine1" and joints["UpperLeg_L"] == "LeftUpLeg"
    # the printed map is a rig map file
    (tmp_path / "map.json").write_text(rest)
    again = _ok(
        ["rigs", str(cmu_bvh), "--rig", str(tmp_path / "map.json"), "--checkpoint", str(checkpoint)]
    ).stdout
    assert again.startswith(f"{cmu_bvh}: user ")


def test_rigs_of_a_file_no_preset_fits_exits_1_with_the_message(checkpoint, cmu, tmp_path):
    sk = cmu.skeleton.replace(names=tuple(f"bone{i}" for i in range(cmu.skeleton.num_joints)))
    src = tmp_path / "odd.bvh"
    bvh.save(cmu.replace(skeleton=sk), src)
    line = _failed(["rigs", str(src), "--checkpoint", str(checkpoint)], code=1)
    assert line.startswith(f"error: {src}: no user joint found for the model's Hips, Spine")
    assert "pass a rig map" in line


def test_out_units_and_up_axis_change_the_written_skeleton(checkpoint, cmu, cmu_bvh, tmp_path):
    out = tmp_path / "out.bvh"
    common = ["--iterations", "0", "--checkpoint", str(checkpoint), "--out-up-axis", "z"]
    _ok(["reconstruct", str(cmu_bvh), str(out), *common, "--out-units", "in"])
    # a BVH says neither: its raw offsets are the rig's turned to Z up, in inches
    raw = bvh.load(out, units="in", up_axis="z")
    C = axis_change("y", "z")
    np.testing.assert_allclose(raw.skeleton.offsets, cmu.skeleton.offsets @ C.T / 2.54, atol=1e-4)
    hips = raw.root_positions[:, 2]  # up is z now: the hips stand about a metre above the floor
    assert np.all((hips > 0.6 / 0.0254) & (hips < 1.3 / 0.0254))
    # a JSON result records them, and takes the rotation format
    json_out = tmp_path / "out.json"
    _ok(["reconstruct", str(cmu_bvh), str(json_out), *common, "--out-units", "mm", "--rotation-format", "6d"])
    doc = json.loads(json_out.read_text())
    assert doc["units"] == "mm" and doc["skeleton"]["up_axis"] == "z" and doc["rotation_format"] == "6d"
    same = json_motion.load(json_out)
    np.testing.assert_allclose(same.skeleton.offsets, raw.skeleton.offsets * 25.4, atol=1e-3)


def test_sample_on_a_target_rig(checkpoint, cmu, cmu_bvh, tmp_path):
    _ok(
        ["sample", str(tmp_path), "--count", "2", "--target-rig", str(cmu_bvh), "--json"]
        + ["--checkpoint", str(checkpoint)]
    )
    for i in range(2):
        back = bvh.load(tmp_path / f"sample_{i:03d}.bvh")
        assert back.skeleton.names == cmu.skeleton.names
        np.testing.assert_allclose(back.skeleton.offsets, cmu.skeleton.offsets, atol=1e-4)
        assert json_motion.load(tmp_path / f"sample_{i:03d}.json").skeleton.names == cmu.skeleton.names


def test_sample_on_a_target_rig_no_preset_fits_is_refused(checkpoint, cmu, tmp_path):
    sk = cmu.skeleton.replace(names=tuple(f"bone{i}" for i in range(cmu.skeleton.num_joints)))
    target = tmp_path / "odd.bvh"
    bvh.save(cmu.replace(skeleton=sk), target)
    line = _failed(
        ["sample", str(tmp_path / "out"), "--target-rig", str(target)] + ["--checkpoint", str(checkpoint)]
    )
    assert "no user joint found for the model's Hips" in line


def test_inbetween_of_keyframes_with_a_skeleton_block_comes_back_on_it_with_the_keys_exact(
    checkpoint, cmu, tmp_path
):
    frames = [0, 20, 39]
    keys = keyframes_io.document_of(cmu, frames)
    src = tmp_path / "keys.json"
    src.write_text(json.dumps(keys))
    out = tmp_path / "out.json"
    _ok(["inbetween", str(src), str(out), "--iterations", "1", "--checkpoint", str(checkpoint)])
    back = json_motion.load(out)
    assert back.skeleton.names == cmu.skeleton.names and back.num_frames == cmu.num_frames
    assert back.skeleton.units == "cm"
    # the values the document gives, to the 7 decimals a JSON motion is written with (the readers
    # renormalize quaternions, which moves a rounded one by up to 1e-7)
    written = json.loads(out.read_text())
    for f, key in zip(frames, keys["keyframes"]):
        np.testing.assert_allclose(written["rotations"][f], key["rotations"], rtol=0, atol=2e-7)
        np.testing.assert_allclose(written["root_positions"][f], key["root_position"], rtol=0, atol=2e-7)
    assert not np.allclose(back.rotations[10], cmu.rotations[10], atol=1e-3)  # in between: the prior's


def test_inbetween_of_keyframes_without_a_skeleton_block_reads_them_on_the_models(model, tmp_path):
    out = tmp_path / "out.json"
    _ok(["inbetween", str(EXAMPLES / "keyframes_walk.json"), str(out), "--iterations", "0"])
    assert json_motion.load(out).skeleton.names == model.skeleton.names
