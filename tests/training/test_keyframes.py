from dataclasses import replace

import pytest
import torch

from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.model.config import TINY, TRAIN_CONFIGS
from nemf_core.training.keyframes import PATTERNS, sample_pattern
from nemf_core.training.trainer import Run, train


@pytest.mark.parametrize("kind", list(PATTERNS))
def test_every_pattern_keys_the_first_frame_and_stays_inside_the_request(kind):
    g = torch.Generator().manual_seed(3)
    for _ in range(20):
        jm, rm, valid, got = sample_pattern(128, 21, g, kind)
        assert got == kind
        assert rm[0] and jm[0, 0] and valid[0]
        assert not (jm & ~valid[:, None]).any() and not (rm & ~valid).any()
        T = int(valid.sum())
        assert valid[:T].all()  # the request is the first T frames
        if kind == "lafan1":
            assert 16 <= T <= 56
            assert rm.nonzero().flatten().tolist() == [*range(10), T - 1]
            assert jm[rm].all()
        elif kind == "gap":
            missing = (~rm).nonzero().flatten()
            assert 5 <= len(missing) <= 45 and bool((missing.diff() == 1).all())
        elif kind == "root_only":
            assert not jm[:, 1:].any()
        elif kind == "full":
            assert jm.all() and rm.all()


def test_patterns_are_drawn_with_every_kind():
    g = torch.Generator().manual_seed(0)
    kinds = {sample_pattern(128, 5, g)[3] for _ in range(200)}
    assert kinds == set(PATTERNS)


@pytest.mark.slow
def test_the_keyframe_encoder_trains_on_mirrored_clips_and_is_bundled(
    tiny_dataset, tiny_checkpoint, tmp_path
):
    from nemf_core.model.checkpoint import bundle_checkpoints

    cfg = replace(TRAIN_CONFIGS["tiny"], epochs=2, mirror=True)
    summary = train(
        Run("keyframe_encoder", tiny_dataset, tmp_path / "k", TINY, cfg, progress=False, base=tiny_checkpoint)
    )
    assert summary["epochs_done"] == 2 and summary["best_val"] < float("inf")
    model = load_checkpoint(tmp_path / "k" / "best.safetensors")
    assert model.keyframe_encoder is not None
    assert {"prior", "gmp", "keyframe_encoder"} <= set(model.metadata["metrics"])
    base = load_checkpoint(tiny_checkpoint)
    for (k, a), (_, b) in zip(base.prior.state_dict().items(), model.prior.state_dict().items()):
        assert torch.equal(a, b), f"the prior must stay frozen: {k}"
    bundled = bundle_checkpoints(
        tiny_checkpoint,
        tiny_checkpoint,
        tmp_path / "b.safetensors",
        keyframe_encoder_path=tmp_path / "k" / "best.safetensors",
        inbetween={"iterations": 40, "lr": 0.03, "contact": 0.5},
    )
    from nemf_core.tasks.inbetween import default_config

    cfg = default_config(load_checkpoint(bundled))
    assert (cfg.iterations, cfg.lr, cfg.lambda_contact) == (40, 0.03, 0.5)


def test_an_encoder_for_another_prior_is_refused_in_a_bundle(tiny_dataset, tiny_checkpoint, tmp_path):
    from nemf_core.errors import CheckpointError
    from nemf_core.model.checkpoint import bundle_checkpoints, save_checkpoint
    from nemf_core.model.keyframe_encoder import KeyframeEncoder

    base = load_checkpoint(tiny_checkpoint)
    enc = KeyframeEncoder.from_prior(base.prior, base.skeleton.parents)
    with torch.no_grad():
        for p in base.prior.parameters():
            p.add_(1.0)
    other = save_checkpoint(tmp_path / "o.safetensors", base.metadata, base.prior, base.gmp, enc)
    with pytest.raises(CheckpointError, match="another prior"):
        bundle_checkpoints(
            tiny_checkpoint, tiny_checkpoint, tmp_path / "b.safetensors", keyframe_encoder_path=other
        )


@pytest.mark.slow
def test_prior_training_on_mirrored_clips_from_a_checkpoint_stops_when_validation_stalls(
    tiny_dataset, tiny_checkpoint, tmp_path
):
    cfg = replace(TRAIN_CONFIGS["tiny"], epochs=30, mirror=True, patience=1, lr=0.0)
    summary = train(
        Run("prior", tiny_dataset, tmp_path / "p", TINY, cfg, progress=False, init=tiny_checkpoint)
    )
    # lr 0: the weights are the checkpoint's, validation cannot improve after the first epoch
    assert summary["epochs_done"] == 2 and "no better validation loss" in summary["stopped"]
    start = load_checkpoint(tiny_checkpoint).prior.state_dict()
    got = load_checkpoint(tmp_path / "p" / "best.safetensors", parts=("prior",)).prior.state_dict()
    for k in start:
        assert torch.equal(start[k], got[k]), k


@pytest.mark.slow
def test_the_keyframe_encoder_command_trains_for_a_checkpoint(tiny_dataset, tiny_checkpoint, tmp_path):
    import json

    from typer.testing import CliRunner

    from nemf_apps.cli import app

    out = tmp_path / "k"
    args = ["train", "keyframe-encoder", "--base", str(tiny_checkpoint), "--config", "tiny"]
    args += ["--data", str(tiny_dataset), "--out", str(out), "--epochs", "1", "--threads", "1"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert json.loads(r.output.strip().splitlines()[-1])["kind"] == "keyframe_encoder"
    assert load_checkpoint(out / "best.safetensors").keyframe_encoder is not None
    missing = CliRunner().invoke(app, ["train", "keyframe-encoder", "--data", str(tiny_dataset)])
    assert missing.exit_code == 2 and "--base" in missing.output
