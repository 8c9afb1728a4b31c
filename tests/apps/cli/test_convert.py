import json

import numpy as np
from typer.testing import CliRunner

from nemf_apps.cli import app
from nemf_core.io import bvh
from nemf_core.motion.kinematics import motion_global_positions
from tests.io import gltf_validator

runner = CliRunner()

# A 4-joint creature with a different rotation order on every joint, a 6-channel root in another
# channel order, Mixamo-style names and 60 fps.
CREATURE = """HIERARCHY
ROOT rig:Pelvis
{
  OFFSET 0 0 0
  CHANNELS 6 Zposition Xposition Yposition Yrotation Xrotation Zrotation
  JOINT rig:Tail
  {
    OFFSET 0 0 -20
    CHANNELS 3 Xrotation Zrotation Yrotation
    End Site
    {
      OFFSET 0 0 -15
    }
  }
  JOINT rig:Neck
  {
    OFFSET 0 10 25
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT rig:Head
    {
      OFFSET 0 5 12
      CHANNELS 3 Yrotation Zrotation Xrotation
      End Site
      {
        OFFSET 0 0 8
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0166667
1.5 0.0 50.0 10 20 30 5 -40 12 33 -7 80 170 45 -60
2.0 0.5 51.0 -15 25 35 -5 45 -12 -33 17 -80 -170 -45 60
2.5 1.0 52.0 89.5 91 -179 15 55 22 3 -71 8 10 89.9 0
"""


def test_convert_bvh_json_bvh_keeps_positions_on_another_skeleton(tmp_path):
    src = tmp_path / "creature.bvh"
    src.write_text(CREATURE)
    js, back = tmp_path / "creature.json", tmp_path / "back.bvh"
    for a, b in ((src, js), (js, back)):
        result = runner.invoke(app, ["convert", str(a), str(b)])
        assert result.exit_code == 0, result.output
    doc = json.loads(js.read_text())
    assert doc["joints"] == ["rig:Pelvis", "rig:Tail", "rig:Neck", "rig:Head"]
    assert doc["rotation_format"] == "quat_wxyz" and doc["fps"] == 60.0
    original, final = bvh.load(src), bvh.load(back)
    assert final.skeleton.euler_orders == ("YXZ", "XZY", "ZYX", "YZX")
    err = np.abs(motion_global_positions(original, True) - motion_global_positions(final, True)).max()
    assert err < 1e-3


def test_convert_changes_units_on_request(tmp_path):
    src = tmp_path / "creature.bvh"
    src.write_text(CREATURE)
    out = tmp_path / "m.json"
    assert runner.invoke(app, ["convert", str(src), str(out), "--out-units", "m"]).exit_code == 0
    doc = json.loads(out.read_text())
    assert doc["units"] == "m"
    np.testing.assert_allclose(doc["root_positions"][0], [0.0, 0.5, 0.015])


def test_convert_reports_a_malformed_file_with_its_line(tmp_path):
    src = tmp_path / "bad.bvh"
    src.write_text(CREATURE.replace("OFFSET 0 5 12", "OFFSET 0 5"))
    result = runner.invoke(app, ["convert", str(src), str(tmp_path / "x.json")])
    assert result.exit_code == 2
    assert "line 21" in result.output and "OFFSET" in result.output


def test_convert_rejects_an_unknown_extension(tmp_path):
    src = tmp_path / "creature.bvh"
    src.write_text(CREATURE)
    result = runner.invoke(app, ["convert", str(src), str(tmp_path / "x.fbx")])
    assert result.exit_code == 2 and ".fbx" in result.output and ".glb" in result.output


def test_convert_bvh_to_glb_that_the_khronos_validator_accepts(tmp_path):
    src = tmp_path / "creature.bvh"
    src.write_text(CREATURE)
    out = tmp_path / "creature.glb"
    result = runner.invoke(app, ["convert", str(src), str(out), "--up-axis", "z"])
    assert result.exit_code == 0, result.output
    assert "3 frames, 4 joints, 60 fps" in result.output
    report = gltf_validator.report(out)
    gltf_validator.assert_valid(report)
    assert report["info"]["animationCount"] == 1 and report["info"]["hasSkins"]


def test_convert_turns_the_up_axis_on_request(tmp_path):
    src = tmp_path / "creature.bvh"
    src.write_text(CREATURE)
    out = tmp_path / "m.json"
    assert runner.invoke(app, ["convert", str(src), str(out), "--out-up-axis", "z"]).exit_code == 0
    doc = json.loads(out.read_text())
    assert doc["skeleton"]["up_axis"] == "z"
    np.testing.assert_allclose(doc["root_positions"][0], [0.0, -1.5, 50.0], atol=1e-9)  # (x, -z, y)
    result = runner.invoke(app, ["convert", str(src), str(out), "--out-up-axis", "x"])
    assert result.exit_code == 2 and "up axis" in result.output
