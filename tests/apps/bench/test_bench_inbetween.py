"""``nemf bench inbetween``: windows, baselines, method specs of NeMF variants, rows, tables and the command."""

import csv
import json
import math
import shutil

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from nemf_apps.bench import inbetween as bench
from nemf_apps.cli import app
from nemf_core import cpu
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.motion.ops import drop_root, heading_angles
from nemf_core.optimization.iterations import DEFAULT_ITERATIONS
from nemf_core.rotations import quat_to_matrix
from tests.data.corpus import walker


@pytest.fixture(scope="module")
def model(tiny_checkpoint):
    return load_checkpoint(tiny_checkpoint)


@pytest.fixture(scope="module")
def windows(model):
    return bench.lafan_windows(model, [drop_root(walker(150, seed=3)).to_units("m")])


@pytest.fixture(scope="module")
def encoder_checkpoint(tiny_checkpoint, tmp_path_factory):
    """The tiny model with a (warm-started) keyframe encoder and 7 in-betweening iterations recorded for it."""
    from nemf_core.model.checkpoint import save_checkpoint
    from nemf_core.model.keyframe_encoder import KeyframeEncoder

    base = load_checkpoint(tiny_checkpoint)
    enc = KeyframeEncoder.from_prior(base.prior, base.skeleton.parents)
    meta = {**base.metadata, "inbetween": {"iterations": 7}}
    path = tmp_path_factory.mktemp("encoder_model") / "with_encoder.safetensors"
    return save_checkpoint(path, meta, base.prior, base.gmp, enc)


def cells(line: str) -> list[str]:
    """The cells of a markdown table row."""
    return [c.strip() for c in line.strip().strip("|").split("|")]


def run_cli(*args):
    return CliRunner().invoke(app, ["bench", "inbetween", *map(str, args)])


# ---------------------------------------------------------------- windows and baselines


def test_windows_are_cut_every_40_frames_and_canonicalized(model, windows):
    assert len(windows) == 3 and windows.quats.shape[1] == bench.WINDOW
    assert windows.root[..., [0, 2]].mean(dim=1).abs().max() < 1e-9  # mean horizontal root removed
    fwd = torch.as_tensor(model.profile.root_forward, dtype=torch.float64)
    yaw = heading_angles(quat_to_matrix(windows.quats[:, bench.CONTEXT - 1, 0]), fwd, "y")
    assert yaw.abs().max() < 1e-9  # facing the reference axis at the last context frame


def test_the_subset_spreads_over_the_whole_set(windows):
    sub = windows.subset(2)
    assert torch.equal(sub.quats[1], windows.quats[-1])


def test_interp_is_exact_on_linear_motion_and_zero_velocity_is_not(model, windows):
    w = bench.Windows(windows.quats[:, :1].expand_as(windows.quats).clone(), windows.root.clone())
    w.root[:] = torch.linspace(0, 1, bench.WINDOW, dtype=torch.float64)[None, :, None] * torch.tensor(
        [1.0, 0.0, 2.0], dtype=torch.float64
    )
    std = torch.ones(model.skeleton.num_joints, 3, dtype=torch.float64)
    rows = bench.benchmark_lafan(
        model, w, std, {"Zero-Vel": bench.zero_velocity, "Interp": bench.interpolation}, [15]
    )
    by = {r["method"]: r for r in rows}
    assert by["Interp"]["L2P"] < 1e-9 and by["Interp"]["L2Q"] < 1e-9
    assert by["Zero-Vel"]["L2P"] > 0.1


def test_zero_velocity_repeats_the_last_context_frame(windows):
    T = bench.CONTEXT + 5 + 1
    rot_mask, root_mask = bench.lafan_masks(T, windows.quats.shape[2], 5, len(windows))
    q, p = bench.zero_velocity(windows.quats[:, :T], windows.root[:, :T], rot_mask, root_mask)
    assert torch.equal(
        q[:, bench.CONTEXT : bench.CONTEXT + 5],
        windows.quats[:, bench.CONTEXT - 1 : bench.CONTEXT].expand(-1, 5, -1, -1),
    )
    assert torch.equal(p[:, -1], windows.root[:, T - 1])


def test_nemf_protocol_masks():
    gap = bench.nemf_mask("gap", 10, 128)
    assert (~gap).nonzero().flatten().tolist() == list(range(59, 69))
    keys = bench.nemf_mask("keyframes", 20, 128)
    assert keys.nonzero().flatten().tolist() == [0, 20, 40, 60, 80, 100, 120, 127]


def test_nemf_keeps_the_context_and_target_frames(model, windows):
    T = bench.CONTEXT + 5 + 1
    rot_mask, root_mask = bench.lafan_masks(T, windows.quats.shape[2], 5, len(windows))
    complete = bench.nemf_completion(model, bench.TTOConfig(iterations=2), batch_size=2, start="slerp")
    q, p = complete(windows.quats[:, :T], windows.root[:, :T], rot_mask, root_mask)
    assert q.shape == (3, T, model.skeleton.num_joints, 4)
    np.testing.assert_allclose(
        p[:, root_mask[0]].numpy(), windows.root[:, :T][:, root_mask[0]].numpy(), atol=1e-9
    )


# ---------------------------------------------------------------- method specs


def test_specs_parse_with_their_defaults():
    assert bench.parse_method("Interp").kind == "Interp"
    assert bench.parse_method("zero-vel").kind == "Zero-Vel"
    nemf = bench.parse_method("NeMF")
    assert (nemf.kind, nemf.start, nemf.iterations, nemf.lr, nemf.contact, nemf.lock, nemf.checkpoint) == (
        "NeMF",
        None,
        None,
        None,  # unset: the model's in-betweening defaults
        None,
        False,
        None,
    )
    assert bench.parse_method("lr=0.02").lr == 0.02
    s = bench.parse_method(
        "start=slerp, iterations=600,contact=0.5,lock=1,checkpoint=m/x.safetensors,label=Mine"
    )
    assert (s.kind, s.start, s.iterations, s.contact, s.lock, str(s.checkpoint), s.label) == (
        "NeMF",
        "slerp",
        600,
        0.5,
        True,
        "m/x.safetensors",
        "Mine",
    )
    assert bench.parse_method("lock=0").lock is False


@pytest.mark.parametrize(
    ("spec", "named"),
    [
        ("start=slerp,foo=1", "'foo'"),
        ("start=sideways", "start="),
        ("iterations=-3", "iterations="),
        ("iterations=many", "iterations="),
        ("contact=x", "contact="),
        ("contact=-1", "contact="),
        ("lock=2", "lock="),
        ("label=", "label="),
        ("slerp", "'slerp'"),
        ("start=slerp,start=auto", "'start'"),
        ("method=magic", "method="),
    ],
)
def test_bad_specs_are_refused_naming_the_spec_and_the_key(spec, named):
    with pytest.raises(bench.MethodSpecError) as e:
        bench.parse_method(spec)
    assert repr(spec) in str(e.value) and named in str(e.value)


def test_transition_methods_parse_and_need_a_transition_model(model, tiny_checkpoint):
    assert bench.parse_method("method=transition").method == "transition"
    assert bench.parse_method("method=transition+nemf,iterations=10").iterations == 10
    with pytest.raises(bench.MethodSpecError, match="no transition model"):
        bench.resolve_methods([bench.parse_method("method=transition")], lambda p: model, tiny_checkpoint)


def test_labels_iterations_and_one_load_per_checkpoint(model, tiny_checkpoint, tmp_path):
    other = tmp_path / "other.safetensors"
    shutil.copy(tiny_checkpoint, other)
    loads = []

    def load(path):
        loads.append(bench.checkpoint_key(path))
        return model

    specs = [
        "Zero-Vel",
        "Interp",
        "NeMF",
        "start=slerp,iterations=50",
        "iterations=3,contact=1",
        "contact=0.5,lock=1",
        f"checkpoint={tiny_checkpoint},start=auto",
        f"checkpoint={other},iterations=2",
        f"checkpoint={other},label=Mine",
    ]
    variants = bench.resolve_methods([bench.parse_method(s) for s in specs], load, tiny_checkpoint)
    assert [v.label for v in variants] == [
        "Zero-Vel",
        "Interp",
        "NeMF",
        "NeMF slerp+50",
        "NeMF auto+3+contact",
        "NeMF+contact0.5+lock",
        f"NeMF auto+{DEFAULT_ITERATIONS}",
        "NeMF auto+2 (other)",
        "Mine",
    ]
    assert sorted(loads) == sorted({bench.checkpoint_key(tiny_checkpoint), bench.checkpoint_key(other)})
    nemf = {v.label: v for v in variants if v.is_nemf}
    assert nemf["NeMF"].config.iterations == DEFAULT_ITERATIONS  # the model's default (no encoder)
    assert nemf["NeMF auto+3+contact"].config.lambda_contact == 1.0
    assert nemf["NeMF+contact0.5+lock"].lock is True and nemf["NeMF slerp+50"].lock is False
    assert nemf["NeMF slerp+50"].describe() == "start=slerp,iterations=50,lr=0.1"
    assert nemf["Mine"].checkpoint == other and nemf["NeMF"].checkpoint is None
    # --iterations is the default of the variants that give none
    again = bench.resolve_methods([bench.parse_method(s) for s in specs[2:4]], load, tiny_checkpoint, 9)
    assert [v.config.iterations for v in again] == [9, 50]


def test_the_iteration_default_and_the_encoder_start_come_from_each_model(model, encoder_checkpoint):
    variants = bench.resolve_methods(
        [bench.parse_method(s) for s in ("NeMF", "start=encoder", "start=slerp")],
        load_checkpoint,
        encoder_checkpoint,
    )
    assert [(v.label, v.config.iterations) for v in variants] == [
        ("NeMF", 7),
        ("NeMF encoder+7", 7),
        ("NeMF slerp+7", 7),
    ]
    with pytest.raises(bench.MethodSpecError, match="start=encoder"):
        bench.resolve_methods([bench.parse_method("start=encoder")], lambda _: model)


def test_two_methods_with_one_label_are_refused(model):
    with pytest.raises(bench.MethodSpecError, match="label"):
        bench.resolve_methods(
            [bench.parse_method(s) for s in ("iterations=5", "label=NeMF auto+5")], lambda _: model
        )
    with pytest.raises(bench.MethodSpecError, match="label"):
        bench.resolve_methods([bench.parse_method("label=Ground truth")], lambda _: model)


# ---------------------------------------------------------------- rows and tables


@pytest.fixture(scope="module")
def variant_methods(model):
    specs = [
        "Zero-Vel",
        "Interp",
        "start=slerp,iterations=1",
        "start=slerp,iterations=4",
        "iterations=2,contact=1",
    ]
    variants = bench.resolve_methods([bench.parse_method(s) for s in specs], lambda _: model)
    return bench.completions(variants, batch_size=2)


def test_variants_with_other_iteration_counts_give_their_own_rows(model, windows, variant_methods):
    std = bench.position_std(model, windows)
    rows = bench.benchmark_lafan(model, windows, std, variant_methods, [5, 15])
    assert [r["method"] for r in rows if r["transition"] == 5] == [
        "Zero-Vel",
        "Interp",
        "NeMF slerp+1",
        "NeMF slerp+4",
        "NeMF auto+2+contact",
        "Ground truth",
    ]
    by = {(r["method"], r["transition"]): r for r in rows}
    assert by["NeMF slerp+1", 15]["L2P"] != by["NeMF slerp+4", 15]["L2P"]
    for r in rows:
        assert math.isfinite(r["foot_skating_cm"]) and r["foot_skating_cm"] >= 0
        if r["method"] != "Ground truth":
            assert math.isfinite(r["seconds"]) and r["seconds"] > 0
            assert all(math.isfinite(r[k]) for k in ("L2Q", "L2P", "NPSS"))
    assert set(by["Ground truth", 5]) == {"protocol", "transition", "method", "windows", "foot_skating_cm"}

    lines = bench.format_tables(rows, "val", "batches of 2")
    text = "\n".join(lines)
    assert (
        "| method | L2Q 5 | L2Q 15 | L2P 5 | L2P 15 | NPSS 5 | NPSS 15 | skating 5 | skating 15 | s 5 | s 15 |"
        in text
    )
    assert "| Ground truth |  |  |  |  |  |  | " in text  # its foot skating only
    ratio = lines.index("| method / Interp | L2Q 5 | L2Q 15 | L2P 5 | L2P 15 |")
    assert [cells(line)[0] for line in lines[ratio + 2 : ratio + 5]] == [
        "NeMF slerp+1",
        "NeMF slerp+4",
        "NeMF auto+2+contact",
    ]
    cell = by["NeMF slerp+4", 15]["L2P"] / by["Interp", 15]["L2P"]
    assert cells(lines[ratio + 3])[4] == f"x{cell:.2f}"


def test_the_nemf_protocol_runs_a_method_list(model, tiny_dataset, variant_methods):
    from nemf_core.data.dataset import DatasetFolder

    clips = bench.split_clips(DatasetFolder(tiny_dataset), "val").subset(1)
    methods = {k: variant_methods[k] for k in ("Interp", "NeMF slerp+1", "NeMF auto+2+contact")}
    rows = bench.benchmark_nemf_protocol(model, clips, methods, [10], [20])
    assert [(r["mode"], r["method"]) for r in rows] == [
        (mode, m) for mode in ("gap", "keyframes") for m in (*methods, "Ground truth")
    ]
    assert all(math.isfinite(r["seconds"]) for r in rows if r["method"] != "Ground truth")
    text = "\n".join(bench.format_tables(rows, "val", "batches of 2"))
    assert "| foot skating (cm/frame) | s per in-betweening |" in text
    assert "| gap 10 | NeMF slerp+1 |" in text and "| keyframes every 20 | ground truth |" in text


# ---------------------------------------------------------------- the command


def test_the_command_compares_variants_and_writes_csv_and_json(tiny_dataset, tiny_checkpoint, tmp_path):
    out = tmp_path / "rows.csv"
    common = [
        "--data",
        tiny_dataset,
        "--checkpoint",
        tiny_checkpoint,
        "--split",
        "val",
        "--limit",
        2,
        "--transitions",
        "5,15",
        "--gaps",
        10,
        "--keyframe-steps",
        20,
        "--batch-size",
        2,
        "--threads",
        1,
    ]
    methods = [
        "--method",
        "Interp",
        "--method",
        "start=slerp,iterations=1",
        "--method",
        "iterations=3,label=Three",
    ]
    r = run_cli(*common, *methods, "--csv", out)
    assert r.exit_code == 0, r.output
    assert r.stdout.splitlines()[0] == f"cpu: {cpu.cpu_features().describe()}"
    assert "batches of 2, 1 threads, fp32 TTO" in r.stdout
    assert "NeMF slerp+1: start=slerp,iterations=1,lr=0.1; Three: start=auto,iterations=3,lr=0.1" in r.stdout
    assert "| NeMF slerp+1 | x" in r.stdout and "| Three | x" in r.stdout  # the ratio table
    assert "| gap 10 | Three |" in r.stdout and "| keyframes every 20 | ground truth |" in r.stdout
    rows = list(csv.DictReader(out.open()))
    assert {row["method"] for row in rows} == {"Interp", "NeMF slerp+1", "Three", "Ground truth"}
    assert {row["spec"] for row in rows if row["method"] == "Three"} == {"start=auto,iterations=3,lr=0.1"}
    lafan = [row for row in rows if row["protocol"] == "lafan1"]
    assert len(lafan) == 2 * 4
    assert all(float(row["foot_skating_cm"]) >= 0 for row in lafan)
    assert all(float(row["seconds"]) > 0 for row in lafan if row["method"] != "Ground truth")

    r = run_cli(*common, "--protocols", "lafan1", "--iterations", 1, "--json")
    assert r.exit_code == 0, r.output
    rows = json.loads(r.stdout)  # the CPU line went to stderr
    assert r.stderr.splitlines()[0] == f"cpu: {cpu.cpu_features().describe()}"
    assert [row["method"] for row in rows if row["transition"] == 5] == [
        "Zero-Vel",
        "Interp",
        "NeMF",
        "Ground truth",
    ]
    assert next(row for row in rows if row["method"] == "NeMF")["spec"] == "start=auto,iterations=1,lr=0.1"


def test_the_command_refuses_a_bad_spec_naming_its_key(tiny_dataset, tiny_checkpoint):
    r = run_cli("--data", tiny_dataset, "--checkpoint", tiny_checkpoint, "--method", "start=slerp,iters=5")
    assert r.exit_code == 2
    assert "'iters'" in r.output and "start=slerp,iters=5" in r.output
