"""``nemf bench inbetween --rig``: the LAFAN1 protocol retargeted to the CMU-style rig at 120 fps."""

import csv

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from nemf_apps.bench import inbetween as bench
from nemf_apps.bench import rig_inbetween as rigs
from nemf_apps.cli import app
from nemf_core.data.build import BuildConfig, build_dataset
from nemf_core.data.dataset import DatasetFolder
from nemf_core.io import bvh
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.motion.motion import Motion
from nemf_core.optimization import TTOConfig
from nemf_core.rotations import axis_angle_to_matrix, matrix_to_quat
from nemf_core.tasks.rigs import binding, reference_pose
from tests.data.corpus import FILES


@pytest.fixture(scope="module")
def model():
    """The bundled model: the tiny fixtures' 12-joint walker has no arms for a CMU rig to stand on."""
    return load_checkpoint(None)


def take(model, frames: int, seed: int) -> Motion:
    """A synthetic take on the model's skeleton in centimetres: the data's mean pose, every joint
    swinging smoothly by up to about 20 degrees, walking forward along +Z."""
    sk = model.skeleton
    g = np.random.default_rng(seed)
    t = np.arange(frames)[:, None, None] / 30.0
    amp = g.uniform(-0.35, 0.35, (1, sk.num_joints, 3))
    freq = g.uniform(0.3, 1.2, (1, sk.num_joints, 3))
    phase = g.uniform(0, 6, (1, sk.num_joints, 3))
    swing = axis_angle_to_matrix(torch.from_numpy(amp * np.sin(2 * np.pi * freq * t + phase)))
    mean = reference_pose(model)
    rest = torch.from_numpy(mean[[max(p, 0) for p in sk.parents]].transpose(0, 2, 1) @ mean)
    rest[0] = torch.from_numpy(mean[0])
    s = t[:, 0, 0]
    root = np.stack([0.05 * np.sin(s), 0.92 + 0.02 * np.sin(6 * s), 1.2 * s], -1)
    return Motion(sk, matrix_to_quat(rest @ swing).numpy(), root, 30.0).to_units("cm")


@pytest.fixture(scope="module")
def full_dataset(model, tmp_path_factory):
    """A dataset folder on the model's skeleton, built from synthetic takes named as the tiny corpus's
    files (39 train and 5 val LAFAN1 windows)."""
    root = tmp_path_factory.mktemp("full")
    (root / "corpus" / "data").mkdir(parents=True)
    for name, (frames, seed) in FILES.items():
        bvh.save(take(model, frames, seed), root / "corpus" / "data" / name)
    build_dataset(root / "corpus", root / "data", BuildConfig(jobs=1), progress=False)
    return root / "data"


@pytest.fixture(scope="module")
def windows(model, full_dataset):
    motions = (m for _, m in DatasetFolder(full_dataset).motions("val"))
    return bench.lafan_windows(model, motions).subset(3)


@pytest.fixture(scope="module")
def scoring(model):
    return rigs.rig_scoring(model, "cmu", 120)


def cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def test_the_rig_windows_are_the_model_windows_resampled_and_retargeted(model, windows, scoring):
    on_rig = scoring.prepare(windows)
    assert scoring.skeleton.num_joints == 31 and scoring.skeleton.names[0] == "Hips"
    assert on_rig.quats.shape == (len(windows), 4 * (bench.WINDOW - 1) + 1, 31, 4)
    assert (scoring.context, scoring.frames(5), scoring.frames(45)) == (40, 20, 180)
    # every 4th frame at 120 fps is a model frame: the model window retargeted frame by frame
    bound = binding(model, scoring.skeleton)
    first = bound.from_model(Motion(model.skeleton, windows.quats[0].numpy(), windows.root[0].numpy(), 30))
    np.testing.assert_allclose(on_rig.quats[0, ::4].numpy(), first.rotations, atol=1e-9)
    np.testing.assert_allclose(on_rig.root[0, ::4].numpy(), first.root_positions / 100, atol=1e-9)


def test_nemf_on_the_rig_gives_back_every_key_exactly(model, windows, scoring):
    w = scoring.prepare(windows)
    T = scoring.context + scoring.frames(5) + 1
    true = (w.quats[:, :T], w.root[:, :T])
    rot_mask, root_mask = bench.lafan_masks(T, 31, scoring.frames(5), len(w), scoring.context)
    complete = scoring.nemf(model, TTOConfig(iterations=1), batch_size=2, start="slerp")
    q, p = complete(*true, rot_mask, root_mask)
    assert q.shape == (len(w), T, 31, 4) and p.shape == (len(w), T, 3)
    assert torch.equal(q[rot_mask], true[0][rot_mask])
    torch.testing.assert_close(p[root_mask], true[1][root_mask], rtol=0, atol=1e-12)
    assert not torch.allclose(q[:, 40:60], true[0][:, 40:60], atol=1e-6)  # the gap is NeMF's own
    moved = p.clone()
    moved[:, 0] += 1e-6
    with pytest.raises(AssertionError, match="moved its keys"):
        rigs.check_keys(*true, q, moved, rot_mask, root_mask)


def test_the_rig_rows_score_its_31_joints_against_its_own_interp(model, windows, scoring):
    std = bench.position_std(model, windows, scoring)
    assert std.shape == (31, 3)
    variants = bench.resolve_methods(
        [bench.parse_method(s) for s in ("Zero-Vel", "Interp", "start=slerp,iterations=1")],
        lambda _: model,
    )
    methods = bench.completions(variants, batch_size=2, scoring=scoring)
    rows = bench.benchmark_lafan(model, windows, std, methods, [5, 15], scoring)
    assert [r["method"] for r in rows] == ["Zero-Vel", "Interp", "NeMF slerp+1"] * 2  # no skating rows
    for r in rows:
        assert (r["rig"], r["rig_fps"], r["rig_joints"]) == ("cmu", 120, 31)
        assert r["gap_frames"] == 4 * r["transition"] and "foot_skating_cm" not in r
        assert all(np.isfinite(r[k]) for k in ("L2Q", "L2P", "NPSS", "seconds"))
    ratios = bench.interp_ratios(rows)
    assert all(ratios["Interp", n, m] == 1.0 for n in (5, 15) for m in ("L2Q", "L2P"))
    lines = bench.format_tables(rows, "val", "batches of 2")
    text = "\n".join(lines)
    assert "LAFAN1 protocol on the cmu rig (31 joints) at 120 fps, 3 val windows" in text
    assert "gap frames at 120 fps: 5: 20, 15: 60" in text
    assert "| method | L2Q 5 | L2Q 15 | L2P 5 | L2P 15 | NPSS 5 | NPSS 15 | s 5 | s 15 |" in text
    at = lines.index("| method / Interp | L2Q 5 | L2Q 15 | L2P 5 | L2P 15 |")
    assert cells(lines[at + 2])[0] == "NeMF slerp+1"
    assert cells(lines[at + 2])[3] == f"x{ratios['NeMF slerp+1', 5, 'L2P']:.2f}"
    # Interp and Zero-Vel work on the rig's own local rotations and root: a pose held on the rig while
    # its root moves in a line is Interp's exactly, not Zero-Vel's
    w = scoring.prepare(windows)
    ramp = torch.linspace(0, 1, w.root.shape[1], dtype=torch.float64)[None, :, None]
    line = bench.Windows(
        w.quats[:, :1].expand_as(w.quats).clone(),
        (ramp * torch.tensor([1.0, 0.0, 2.0])).expand_as(w.root).clone(),
    )
    on = bench.Scoring(scoring.skeleton, 120, steps=4, rig="cmu")  # windows already on the rig
    baselines = {"Zero-Vel": bench.zero_velocity, "Interp": bench.interpolation}
    flat = {r["method"]: r for r in bench.benchmark_lafan(model, line, std, baselines, [5], on)}
    assert flat["Interp"]["L2P"] < 1e-6 and flat["Interp"]["L2Q"] < 1e-6  # SLERP of equal quats: ~1e-8
    assert flat["Zero-Vel"]["L2P"] > 0.01


def test_a_transition_longer_than_the_window_is_refused(model, windows, scoring):
    std = torch.ones(31, 3, dtype=torch.float64)
    with pytest.raises(bench.TransitionError, match="transition of 60"):
        bench.benchmark_lafan(model, windows, std, {"Interp": bench.interpolation}, [5, 60], scoring)


def test_the_command_runs_on_the_rig(full_dataset, tmp_path):
    out = tmp_path / "rows.csv"
    common = ["--data", full_dataset, "--split", "val", "--threads", 1]
    args = [*common, "--protocols", "lafan1", "--limit", 2, "--transitions", "5,15", "--batch-size", 2]
    methods = ["--method", "Interp", "--method", "start=slerp,iterations=1"]
    r = CliRunner().invoke(
        app, ["bench", "inbetween", *map(str, args), *methods, "--rig", "cmu", "--csv", str(out)]
    )
    assert r.exit_code == 0, r.output
    assert "LAFAN1 protocol on the cmu rig (31 joints) at 120 fps" in r.stdout
    assert "| NeMF slerp+1 | x" in r.stdout and "| Interp | " in r.stdout
    assert "LAFAN1 protocol, " not in r.stdout  # the model's own table is not run
    rows = list(csv.DictReader(out.open()))
    assert [(row["method"], row["transition"]) for row in rows] == [
        (m, n) for n in ("5", "15") for m in ("Interp", "NeMF slerp+1")
    ]
    assert {(row["rig"], row["rig_fps"], row["rig_joints"]) for row in rows} == {("cmu", "120.0", "31")}
    assert next(row for row in rows if row["method"] == "NeMF slerp+1")["spec"] == (
        "start=slerp,iterations=1,lr=0.1"
    )

    r = CliRunner().invoke(
        app, ["bench", "inbetween", *map(str, args), "--method", "Interp", "--rig", "cmu", "--rig-fps", "60"]
    )
    assert r.exit_code == 0, r.output
    assert "at 60 fps" in r.stdout and "gap frames at 60 fps: 5: 10, 15: 30" in r.stdout


@pytest.mark.parametrize(
    ("extra", "named"),
    [
        (["--rig", "nonesuch"], "nonesuch"),
        (["--rig-fps", "60"], "--rig-fps needs --rig"),
        (["--rig", "cmu", "--protocols", "nemf"], "add lafan1"),
        (["--rig", "cmu", "--transitions", "80"], "transition of 80"),
    ],
)
def test_the_command_refuses_bad_rig_options(full_dataset, extra, named):
    args = ["--data", full_dataset, "--split", "val", "--method", "Interp"]
    r = CliRunner().invoke(app, ["bench", "inbetween", *map(str, args), *extra])
    assert r.exit_code == 2, r.output
    assert named in r.output
