"""The integrated model of the supplement (section 1.1): the field also predicts root velocity and height."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.model.config import TINY, TRAIN_CONFIGS
from nemf_core.training.trainer import Run, train

INTEGRATED = replace(TINY, integrated=True)


@pytest.fixture(scope="module")
def integrated(tiny_dataset, tiny_checkpoint, tmp_path_factory):
    out = tmp_path_factory.mktemp("integrated")
    cfg = replace(TRAIN_CONFIGS["tiny"], epochs=2)
    summary = train(Run("prior", tiny_dataset, out, INTEGRATED, cfg, progress=False, init=tiny_checkpoint))
    return out / "best.safetensors", summary


def test_an_integrated_prior_grows_from_a_separate_one_and_trains_its_root_terms(integrated, tiny_checkpoint):
    path, summary = integrated
    model = load_checkpoint(path)  # no GMP needed
    assert model.gmp is None and model.config.integrated
    metrics = model.metadata["metrics"]["prior"]
    assert {"val_vel", "val_trans", "val_height"} <= set(metrics)
    assert np.isfinite(summary["best_val"])
    base = load_checkpoint(tiny_checkpoint).prior.state_dict()
    grown = torch.load(path.parent / "state.pt", weights_only=True)["model"]
    assert grown["field.global_head.weight"].shape[0] == 10 and base["field.global_head.weight"].shape[0] == 6


def test_an_integrated_model_in_betweens_with_its_own_root_path(integrated):
    from nemf_core.io import keyframes as kfio
    from nemf_core.motion.ops import drop_root
    from nemf_core.tasks.inbetween import inbetween
    from tests.data.corpus import walker
    from tests.tasks.test_inbetween import keyframe_doc

    model = load_checkpoint(integrated[0])
    truth = drop_root(walker(40, seed=3)).to_units("m")
    kf = kfio.from_dict(keyframe_doc(truth, [0, 20, 39]), model.skeleton)
    out = inbetween(model, kf, iterations=3, start="slerp")
    assert out.num_frames == 40 and np.isfinite(out.root_positions).all()
    np.testing.assert_allclose(out.root_positions[20], truth.root_positions[20], atol=1e-6)
    with pytest.raises(ValueError, match="no GMP"):
        from nemf_core.optimization import TTOConfig

        inbetween(model, kf, config=TTOConfig(iterations=1, lambda_contact=1.0), start="slerp")


def test_a_prior_of_another_config_is_refused_as_a_start(tiny_dataset, tiny_checkpoint, tmp_path):
    other = replace(TINY, decoder_width=48)
    with pytest.raises(ValueError, match="another model config"):
        train(
            Run(
                "prior",
                tiny_dataset,
                tmp_path,
                other,
                TRAIN_CONFIGS["tiny"],
                progress=False,
                init=tiny_checkpoint,
            )
        )
