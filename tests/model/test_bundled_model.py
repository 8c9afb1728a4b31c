"""The bundled default checkpoint: it loads from a fresh clone, and what it samples looks human."""

import numpy as np
import pytest

from nemf_core.io import bvh
from nemf_core.model.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint, read_metadata
from nemf_core.motion.kinematics import motion_global_positions
from nemf_core.tasks.sample import sample_motions


@pytest.fixture(scope="module")
def model():
    return load_checkpoint()


@pytest.fixture(scope="module")
def samples(model):
    return sample_motions(model, count=8, seed=0)


def test_the_bundled_checkpoint_is_small_and_describes_its_data_and_license():
    assert DEFAULT_CHECKPOINT.stat().st_size < 60e6
    meta = read_metadata(DEFAULT_CHECKPOINT)
    assert meta["parts"] == ["prior", "gmp", "keyframe_encoder", "transition", "latent_prior"]
    assert meta["inbetween"]["iterations"] < 600  # chosen for its keyframe encoder
    assert meta["inbetween"]["method"] in ("nemf", "transition", "transition+nemf")  # what auto runs
    assert meta["latent_prior"]["centres"] > 1000  # sampling draws around the clips' encodings
    assert meta["data"]["name"] == "Bandai Namco Research Motion Dataset"
    assert meta["license"] == "CC-BY-NC-4.0" and "Bandai Namco Research Inc." in meta["data"]["attribution"]
    assert meta["skeleton"]["joints"][0] == "Hips" and len(meta["skeleton"]["joints"]) == 21
    assert {"prior", "gmp", "keyframe_encoder"} <= set(meta["metrics"])


def test_samples_move_as_the_data_does(model):
    """Drawn around the training clips' encodings, samples walk: their mean horizontal root speed is near
    the training clips' 0.52 m/s (the Gaussian of the encodings gave 0.19, nemf bench sample)."""
    from nemf_apps.bench.sample import root_speed

    motions = sample_motions(model, count=32, seed=1)
    speed = float(np.mean([root_speed(_root(m), m.fps, model.skeleton.up_axis) for m in motions]))
    assert 0.3 < speed < 0.8, speed


def _root(m):
    import torch

    return torch.from_numpy(m.to_units("m").root_positions)[None]


def test_the_bundled_transition_model_in_betweens_the_example_keys_exactly(model):
    from nemf_core.io import keyframes as kfio
    from nemf_core.tasks.inbetween import inbetween
    from tests.service.test_bundled_model import EXAMPLES

    kf = kfio.load(EXAMPLES / "keyframes_walk.json", model.skeleton)
    out = inbetween(model, kf, method="transition")
    assert out.num_frames == kf.length and np.isfinite(out.rotations).all()
    for i, f in enumerate(kf.frames):
        if kf.root_mask[i]:
            np.testing.assert_allclose(out.root_positions[f], kf.root_positions[i], atol=1e-6)
    assert kf.root_mask.any()


def test_samples_keep_the_hips_at_a_human_height(samples):
    for m in samples:
        h = m.root_positions[:, 1]
        assert np.isfinite(h).all() and 0.5 < h.min() and h.max() < 1.3


def test_samples_keep_their_feet_near_the_floor(samples, model):
    feet = [model.skeleton.index(n) for n in model.profile.contact_joints]
    for m in samples:
        lowest = motion_global_positions(m)[:, feet, 1].min()
        assert -0.10 < lowest < 0.15, lowest


def test_samples_have_no_exploding_joints(samples):
    for m in samples:
        P = motion_global_positions(m)
        speed = np.linalg.norm(np.diff(P, axis=0), axis=-1) * m.fps
        assert speed.max() < 8.0  # m/s; sprinting limbs stay under this
        assert np.linalg.norm(P - P[:, :1], axis=-1).max() < 1.2  # every joint within reach of the hips


def test_a_sample_written_as_bvh_reads_back_the_same(samples, tmp_path):
    path = tmp_path / "sample.bvh"
    bvh.save(samples[0].to_units("cm"), path)
    back = bvh.load(path, units="cm").to_units("m")
    np.testing.assert_allclose(motion_global_positions(back), motion_global_positions(samples[0]), atol=1e-5)


def test_the_example_walk_in_betweens_with_planted_feet(model):
    """The example keyframes (four poses of the bundled model's reconstruction of a real walk) come back
    as a walk whose feet stop on the floor between steps, more so with the foot lock."""
    import torch

    from nemf_core.io import keyframes as kfio
    from nemf_core.motion.kinematics import forward_kinematics
    from nemf_core.rotations import quat_to_matrix
    from nemf_core.tasks.inbetween import inbetween
    from tests.service.test_bundled_model import EXAMPLES

    kf = kfio.load(EXAMPLES / "keyframes_walk.json", model.skeleton)
    feet = [model.skeleton.index(n) for n in ("Foot_L", "Foot_R")]

    def planted_frames(motion) -> int:
        m = motion.to_units("m")
        R = quat_to_matrix(torch.from_numpy(m.rotations))
        _, W = forward_kinematics(
            R, torch.from_numpy(m.root_positions), torch.tensor(m.skeleton.offsets), m.skeleton.parents
        )
        speed = (W[1:, feet] - W[:-1, feet])[..., [0, 2]].norm(dim=-1) * model.fps  # horizontal, m/s
        return int((speed.min(dim=1).values < 0.1).sum())

    free, locked = inbetween(model, kf), inbetween(model, kf, foot_lock=True)
    assert planted_frames(free) >= 4
    assert planted_frames(locked) >= 30
