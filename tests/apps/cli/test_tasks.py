"""The task commands: BVH results in centimetres, requests refused before any model loads (one
``error:`` line, exit status 2), option defaults from the core, and no torch at import."""

import inspect
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from nemf_apps.cli import app
from nemf_core.io import bvh, load_motion
from nemf_core.optimization.iterations import MAX_ITERATIONS

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"
runner = CliRunner()


@pytest.fixture
def no_model(monkeypatch):
    """Fail the test if a command loads a checkpoint."""
    import nemf_core.model.checkpoint

    def refuse(*args, **kwargs):
        raise AssertionError("the command loaded a model")

    monkeypatch.setattr(nemf_core.model.checkpoint, "load_checkpoint", refuse)


def _offsets_cm(path: Path) -> np.ndarray:
    return bvh.load(path, units="cm").skeleton.offsets


def _refused(args: list[str]) -> str:
    """The one stderr line of a command that must exit with status 2."""
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    return lines[0]


def test_reconstruct_of_a_json_motion_in_metres_writes_a_bvh_in_centimetres(tmp_path):
    motion = load_motion(EXAMPLES / "motion_a.json", skeleton=None)
    out = tmp_path / "out.bvh"
    result = runner.invoke(
        app, ["reconstruct", str(EXAMPLES / "motion_a.json"), str(out), "--iterations", "0"]
    )
    assert result.exit_code == 0, result.output
    np.testing.assert_allclose(_offsets_cm(out)[1:], 100 * motion.skeleton.offsets[1:], atol=1e-4)


def test_fit_of_a_json_motion_in_metres_writes_a_bvh_in_centimetres(tmp_path):
    motion = load_motion(EXAMPLES / "motion_b.json", skeleton=None)
    out = tmp_path / "out.bvh"
    result = runner.invoke(app, ["fit", str(EXAMPLES / "motion_b.json"), str(out), "--iterations", "1"])
    assert result.exit_code == 0, result.output
    np.testing.assert_allclose(_offsets_cm(out)[1:], 100 * motion.skeleton.offsets[1:], atol=1e-4)


def test_a_json_result_keeps_the_inputs_units(tmp_path):
    out = tmp_path / "out.json"
    result = runner.invoke(
        app, ["reconstruct", str(EXAMPLES / "motion_a.json"), str(out), "--iterations", "0"]
    )
    assert result.exit_code == 0, result.output
    assert json.loads(out.read_text())["units"] == "m"


@pytest.mark.parametrize(
    "args",
    [
        ["reconstruct", str(EXAMPLES / "motion_a.bvh"), "x.fbx"],
        ["inbetween", str(EXAMPLES / "keyframes_walk.json"), "x.fbx"],
        ["compose", str(EXAMPLES / "motion_a.json"), str(EXAMPLES / "motion_b.json"), "x.fbx"],
        ["fit", str(EXAMPLES / "motion_b.json"), "x.fbx"],
    ],
)
def test_an_unknown_output_extension_is_refused_before_the_model_loads(no_model, args):
    assert (
        _refused(args)
        == "error: x.fbx: unknown motion file extension '.fbx'; use one of ['.bvh', '.json', '.glb']"
    )


@pytest.mark.parametrize(
    "args",
    [
        ["reconstruct", str(EXAMPLES / "motion_a.bvh"), "out.bvh"],
        ["inbetween", str(EXAMPLES / "keyframes_walk.json"), "out.bvh"],
        ["interpolate", str(EXAMPLES / "motion_a.json"), str(EXAMPLES / "motion_b.json"), "blend"],
        ["compose", str(EXAMPLES / "motion_a.json"), str(EXAMPLES / "motion_b.json"), "out.bvh"],
    ],
)
def test_iterations_over_the_limit_are_refused_before_the_model_loads(no_model, args):
    line = _refused([*args, "--iterations", "100000000"])
    assert line == f"error: iterations: 100000000 is more than the limit of {MAX_ITERATIONS}"


def test_fit_iterations_over_the_fits_own_cap_are_refused(tmp_path):
    from nemf_core.tasks.fit import FitConfig

    cap = FitConfig().max_iterations
    line = _refused(
        ["fit", str(EXAMPLES / "motion_b.json"), str(tmp_path / "o.bvh"), "--iterations", str(cap + 1)]
    )
    assert line == f"error: iterations: {cap + 1} is more than the limit of {cap}"


def test_a_motion_in_centimetres_declared_as_metres_is_refused_with_a_hint(tmp_path):
    doc = json.loads((EXAMPLES / "motion_a.json").read_text())
    doc["root_positions"] = [[100 * x for x in p] for p in doc["root_positions"]]
    doc["skeleton"]["offsets"] = [[100 * x for x in o] for o in doc["skeleton"]["offsets"]]
    src = tmp_path / "in_cm.json"
    src.write_text(json.dumps(doc))
    line = _refused(["reconstruct", str(src), str(tmp_path / "out.bvh"), "--iterations", "0"])
    assert line.startswith("error: root_positions: the root is ")
    assert line.endswith('over the limit of 10 m; are the lengths in "cm" rather than "m"? (set "units")')


def test_the_iteration_options_default_to_the_cores_constant():
    from nemf_apps.cli.tasks import inbetween, reconstruct
    from nemf_core.optimization import TTOConfig

    assert inspect.signature(reconstruct).parameters["iterations"].default == TTOConfig().iterations
    # in-betweening takes the model's count (its keyframe encoder's, else the constant)
    assert inspect.signature(inbetween).parameters["iterations"].default is None


def test_importing_the_command_line_does_not_import_torch():
    code = "import nemf_apps.cli, sys; assert 'torch' not in sys.modules"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


@pytest.mark.parametrize("threads", [None, 2])
def test_task_commands_run_on_one_torch_thread_unless_told(tmp_path, threads):
    """One thread by default: a second gains nothing at batch 1 and runs 2x slower beside a busy core."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(3)  # not the count the command should set (the tests run on one thread)
    try:
        args = ["sample", str(tmp_path), "--count", "1"] + (["--threads", str(threads)] if threads else [])
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.output
        assert torch.get_num_threads() == (threads or 1)
    finally:
        torch.set_num_threads(before)
