import csv
import json
from dataclasses import replace

import pytest
import torch
from typer.testing import CliRunner

from nemf_core.data.dataset import DatasetFolder
from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.model.transition import TINY_TRANSITION, TransitionModel
from nemf_core.training.data import load_clips
from nemf_core.training.transition import (
    PATTERNS,
    TransitionRun,
    TransitionStep,
    TransitionTrainConfig,
    evaluate,
    learning_rate,
    sample_windows,
    train_transition,
    validation_windows,
    window_masks,
)

TINY_TRAIN = TransitionTrainConfig(batch_size=4, lr=3e-3, warmup_steps=5, mirror=False)


@pytest.mark.parametrize("kind", list(PATTERNS))
def test_every_pattern_keys_the_root_at_the_first_frame(kind):
    g = torch.Generator().manual_seed(0)
    for _ in range(20):
        w = sample_windows(torch.arange(3), 128, 21, g, kind)
        B, T, J = w.rotation_mask.shape
        assert w.root_mask.shape == (B, T) and bool((w.starts + T <= 128).all())
        assert bool(w.root_mask[:, 0].all() and w.rotation_mask[:, 0, 0].all())
        if kind == "lafan1":
            assert 16 <= T <= 71
            assert w.root_mask[0].nonzero().flatten().tolist() == [*range(10), T - 1]
            assert bool(w.rotation_mask[w.root_mask].all())
        elif kind == "root_only":
            assert not w.rotation_mask[..., 1:].any()
        else:
            assert T >= 24 and bool(w.root_mask[:, -1].any())


def test_partial_keys_give_some_joints_only():
    g = torch.Generator().manual_seed(1)
    jm, rm = window_masks("partial", 128, 21, g)
    keyed = jm.any(-1)
    assert 0 < jm[keyed].float().mean() < 0.8


def test_validation_windows_are_fixed_and_give_every_clip_every_pattern():
    a = validation_windows(5, 2, 128, 21, seed=7)
    b = validation_windows(5, 2, 128, 21, seed=7)
    assert [(w.kind, w.clips.tolist(), w.starts.tolist()) for w in a] == [
        (w.kind, w.clips.tolist(), w.starts.tolist()) for w in b
    ]
    assert all(torch.equal(x.rotation_mask, y.rotation_mask) for x, y in zip(a, b))
    for clip in range(5):
        assert sorted(w.kind for w in a if clip in w.clips.tolist()) == sorted(PATTERNS)


def _step(tiny_dataset, tiny_checkpoint, cfg=TINY_TRAIN, seed=0):
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    base = load_checkpoint(tiny_checkpoint, parts=())
    clips = load_clips(DatasetFolder(tiny_dataset), "train")
    J, C = base.skeleton.num_joints, len(base.profile.contact_joints)
    return TransitionStep(base, TransitionModel(TINY_TRANSITION, J, C), cfg, bf16=False), clips, J


def _fit(step, clips, windows, steps):
    """``steps`` AdamW steps over ``windows`` in turn, with the run's warm-up and decay."""
    opt = torch.optim.AdamW(step.net.parameters(), lr=step.cfg.lr)
    for i in range(steps):
        for group in opt.param_groups:
            group["lr"] = learning_rate(i, steps, step.cfg)
        loss = step.total(step.terms(clips, windows[i % len(windows)]))
        opt.zero_grad()
        loss.backward()
        opt.step()


def test_an_untrained_model_scores_as_the_interpolation(tiny_dataset, tiny_checkpoint):
    step, clips, J = _step(tiny_dataset, tiny_checkpoint)
    fixed = validation_windows(8, 8, 128, J, seed=3)
    fill = evaluate(step, clips, fixed, fill_only=True)["total"]
    assert evaluate(step, clips, fixed)["total"] == pytest.approx(fill, rel=1e-6)  # Gram-Schmidt rounds


def test_the_training_loss_falls_over_a_few_dozen_steps(tiny_dataset, tiny_checkpoint):
    step, clips, J = _step(tiny_dataset, tiny_checkpoint, replace(TINY_TRAIN, warmup_steps=10))
    g = torch.Generator().manual_seed(0)
    windows = [sample_windows(torch.arange(i, i + 8), 128, J, g, k) for i, k in zip((0, 8, 13, 0), PATTERNS)]
    before = evaluate(step, clips, windows)
    _fit(step, clips, windows, 40)
    after = evaluate(step, clips, windows)
    assert after["total"] < 0.85 * before["total"]
    assert after["contact"] < 0.8 * before["contact"]


def test_the_pose_terms_fall_as_it_fits_a_batch(tiny_dataset, tiny_checkpoint):
    cfg = replace(TINY_TRAIN, lr=1e-3, warmup_steps=10, lambda_contact=0.0)
    step, clips, J = _step(tiny_dataset, tiny_checkpoint, cfg, seed=0)
    windows = [sample_windows(torch.arange(8), 128, J, torch.Generator().manual_seed(0), "lafan1")]
    before = evaluate(step, clips, windows)
    _fit(step, clips, windows, 120)
    after = evaluate(step, clips, windows)
    assert after["total"] < 0.7 * before["total"]  # rotations, positions, velocities, root
    assert after["pos"] < before["pos"] and after["root"] < before["root"] * 1.5


def _run(data, base, out, **kw):
    return TransitionRun(data, out, base, TINY_TRANSITION, replace(TINY_TRAIN, mirror=True, **kw))


@pytest.mark.slow  # training runs
def test_resuming_continues_from_the_saved_step_as_one_run_would(tiny_dataset, tiny_checkpoint, tmp_path):
    torch.set_num_threads(1)
    first = train_transition(_run(tiny_dataset, tiny_checkpoint, tmp_path / "a", steps=3, steps_per_epoch=2))
    assert first["resumed_from"] == 0 and first["steps_done"] == 3
    second = train_transition(_run(tiny_dataset, tiny_checkpoint, tmp_path / "a", steps=6, steps_per_epoch=2))
    assert second["resumed_from"] == 3 and second["steps_done"] == 6
    rows = list(csv.DictReader((tmp_path / "a" / "log.csv").open()))
    assert [int(r["step"]) for r in rows] == [2, 3, 4, 6]
    straight = train_transition(
        _run(tiny_dataset, tiny_checkpoint, tmp_path / "b", steps=6, steps_per_epoch=2)
    )
    assert straight["last"]["val_total"] == second["last"]["val_total"]
    a = torch.load(tmp_path / "a" / "state.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "b" / "state.pt", weights_only=True)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    best = load_checkpoint(tmp_path / "a" / "best.safetensors")
    assert best.transition is not None and best.metadata["metrics"]["transition"]["step"] in (2, 3, 4, 6)
    assert float(rows[0]["val_fill_pose"]) > 0 and float(rows[0]["val_pose"]) < float(rows[0]["val_total"])


@pytest.mark.slow
def test_the_train_command_trains_and_reports_json(tiny_dataset, tiny_checkpoint, tmp_path):
    from nemf_apps.cli import app

    args = ["train", "transition", "--base", str(tiny_checkpoint), "--data", str(tiny_dataset)]
    args += ["--out", str(tmp_path / "t"), "--steps", "2", "--batch-size", "2", "--threads", "1"]
    sizes = ["width=16", "layers=1", "heads=2", "feedforward=32"]
    args += ["--no-mirror", *(x for size in sizes for x in ("--set", size))]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output.strip().splitlines()[-1])
    assert summary["steps_done"] == 2 and summary["resumed_from"] == 0
    assert 0 < summary["val_fill_pose"] < summary["val_fill_total"]
    assert load_checkpoint(tmp_path / "t" / "best.safetensors").transition.cfg.width == 16
    bad = CliRunner().invoke(app, [*args[:-8], "--set", "depth=3"])
    assert bad.exit_code != 0 and "depth" in bad.output


def test_add_transition_copies_a_trained_model_and_records_the_chosen_method(tiny_checkpoint, tmp_path):
    from nemf_apps.cli import app
    from nemf_core.model.checkpoint import add_transition

    base = load_checkpoint(tiny_checkpoint, parts=())
    torch.manual_seed(3)
    net = TransitionModel(TINY_TRANSITION, base.skeleton.num_joints, len(base.profile.contact_joints))
    with torch.no_grad():
        net.head.weight.normal_(0.0, 0.05)
    trained = add_transition(tiny_checkpoint, net, tmp_path / "run.safetensors", metrics={"step": 7})
    out = tmp_path / "bundle.safetensors"
    args = ["train", "add-transition", "--checkpoint", str(tiny_checkpoint), "--transition", str(trained)]
    result = CliRunner().invoke(app, [*args, "--out", str(out), "--half", "--method", "transition"])
    assert result.exit_code == 0, result.output
    model = load_checkpoint(out)
    assert model.metadata["inbetween"]["method"] == "transition"
    assert model.metadata["metrics"]["transition"]["step"] == 7
    for k, v in net.state_dict().items():  # float16 storage: equal to its rounding
        torch.testing.assert_close(model.transition.state_dict()[k], v.half().float())
    bad = CliRunner().invoke(app, [*args, "--out", str(out), "--method", "sparkle"])
    assert bad.exit_code != 0 and "--method" in bad.output
    none = CliRunner().invoke(app, [*args[:-2], "--transition", str(tiny_checkpoint), "--out", str(out)])
    assert none.exit_code != 0 and "no transition model" in none.output
