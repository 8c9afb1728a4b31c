"""The GMP's contact predictions for motions on any rig (``tasks.contacts``)."""

import numpy as np
import pytest

from nemf_core.model.checkpoint import load_checkpoint
from nemf_core.motion.ops import resample
from nemf_core.rig.stock import stock_skeleton
from nemf_core.tasks.contacts import contact_probabilities, predicted_contacts
from nemf_core.tasks.rigs import binding
from nemf_core.tasks.sample import sample_motions


@pytest.fixture(scope="module")
def model():
    return load_checkpoint(None)


def test_a_motion_on_another_rig_gets_its_models_contacts_under_the_rigs_joint_names(model):
    motion = sample_motions(model, 1, seed=3)[0]
    rig = stock_skeleton(model.skeleton, "mixamo", units="cm")
    on_rig = binding(model, rig).from_model(motion)
    got = predicted_contacts(model, on_rig)
    assert len(got.joints) == len(model.profile.contact_joints)
    assert all(name in rig.names and name.startswith("mixamorig:") for name in got.joints)
    assert any("Foot" in name for name in got.joints) and any("Toe" in name for name in got.joints)
    on_model = contact_probabilities(model, motion)
    assert got.probability.shape == on_model.shape == (motion.num_frames, len(got.joints))
    assert np.abs(got.probability - on_model).max() < 0.05  # the same motion, bound there and back
    assert on_model.min() < 0.2 and on_model.max() > 0.8  # the feet are planted and lifted


def test_at_another_rate_the_probabilities_follow_the_motions_frames(model):
    motion = sample_motions(model, 1, seed=3)[0]
    fast = resample(motion, 60.0)
    p30, p60 = contact_probabilities(model, motion), contact_probabilities(model, fast)
    assert p60.shape[0] == fast.num_frames
    np.testing.assert_allclose(p60[::2][: len(p30)], p30[: len(p60[::2])], atol=0.05)
