"""The GMP's foot-contact predictions for a motion on any rig: which feet are planted at each frame.

The GMP (``model.gmp``) predicts, beside the root's velocity and height, a contact logit per contact
joint of the model's skeleton (``profile.contact_joints``: ankles and toes) and frame. Foot locking
(``tasks.foot_lock``) and the contact term of the optimization use them; results carry them so that a
viewer can mark the planted feet (``service.jobs.runner``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from nemf_core.features.representation import local_features
from nemf_core.model.checkpoint import NeMFModel
from nemf_core.motion.motion import Motion
from nemf_core.motion.ops import resample
from nemf_core.optimization.stopping import ShouldStop, stop_point
from nemf_core.rotations import quat_to_matrix
from nemf_core.tasks.rigs import Rig, motion_on_model


@dataclass(frozen=True)
class Contacts:
    """joints: C joint names (of the motion's rig) standing for the model's contact joints;
    probability: (T, C) the GMP's probability that each is in contact at each of the motion's frames."""

    joints: tuple[str, ...]
    probability: np.ndarray

    def to_dict(self, decimals: int = 3) -> dict:
        """``{"joints": [...], "probability": [[...], ...]}`` (frames by joints), rounded."""
        return {"joints": list(self.joints), "probability": np.round(self.probability, decimals).tolist()}


def contact_probabilities(model: NeMFModel, motion: Motion) -> np.ndarray:
    """(T, C) contact probabilities for a motion on the model's skeleton (metres, any frame rate). The
    GMP is a convolution trained at the model's rate: it reads the motion resampled to that rate, and
    its probabilities are interpolated back to the motion's frames."""
    sk = model.skeleton
    at_model = resample(motion, model.fps)
    R = quat_to_matrix(torch.from_numpy(at_model.rotations)).float()[None]
    offsets = torch.as_tensor(sk.offsets, dtype=torch.float32)
    with torch.no_grad():
        feats = local_features(R, offsets, sk.parents, model.fps)
        p = torch.sigmoid(model.gmp(feats)["contact_logits"].float())[0].double().numpy()
    if at_model.num_frames != motion.num_frames or motion.fps != model.fps:
        times = np.arange(motion.num_frames) * (model.fps / motion.fps)
        src = np.arange(at_model.num_frames)
        p = np.stack([np.interp(times, src, c) for c in p.T], axis=1)
    return p


def predicted_contacts(
    model: NeMFModel, motion: Motion, rig: Rig = "auto", should_stop: ShouldStop | None = None
) -> Contacts:
    """The GMP's contact probabilities for ``motion`` on its own rig (bound to the model through
    ``rig``), named by the rig's joints that stand for the model's contact joints; ``should_stop`` is
    checked after the retargeting (TaskStopped, ``optimization.stopping``)."""
    on_model, bound, _ = motion_on_model(model, motion, rig)
    stop_point(should_stop, "contacts")
    sk = model.skeleton
    names = tuple(bound.user.names[bound.user_index[sk.index(n)]] for n in model.profile.contact_joints)
    return Contacts(names, contact_probabilities(model, on_model))


__all__ = ["Contacts", "contact_probabilities", "predicted_contacts"]
