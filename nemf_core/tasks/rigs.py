"""Model tasks on a user's own rig: bind the input's skeleton to the model's, run, and map back.

Every task takes ``rig``: ``"auto"`` (a preset recognised from the joint names, the model's own first),
a preset name (``nemf_core.rig.PRESETS``) or a map ``{model joint: user joint}`` that overrides the
recognised one. Inputs go to the model's skeleton through ``RigBinding.to_model``; results come back on
the input's rig, in its units and up axis, through ``RigBinding.from_model`` (reconstruction passes the
input as ``source``, so joints the model does not drive keep their own animation). A motion on the
model's own skeleton binds as the identity: its results are what they were before rigs existed.
"""

from __future__ import annotations

import numpy as np
import torch

from nemf_core.errors import TaskInputError
from nemf_core.features.channels import ROTATION
from nemf_core.model.checkpoint import NeMFModel
from nemf_core.motion.motion import Motion
from nemf_core.motion.ops import drop_root, is_static_root
from nemf_core.motion.skeleton import Skeleton
from nemf_core.rig import RigBinding, bind, resolve_rig
from nemf_core.rotations import sixd_to_matrix
from nemf_core.tasks.lengths import check_motion_lengths

Rig = str | dict[str, str] | None
"""What a task's ``rig`` argument may be: "auto", a preset name, or a map {model joint: user joint}."""


def reference_pose(model: NeMFModel) -> np.ndarray | None:
    """(J, 3, 3) the training data's mean local rotations as matrices (the pose that settles each bone's
    twist when binding a rig, ``nemf_core.rig.bind``), or None for a checkpoint without statistics."""
    mean = model.metadata.get("stats", {}).get("local_mean")
    if mean is None:
        return None
    six = torch.as_tensor(np.asarray(mean, dtype=np.float64))[:, ROTATION]
    return sixd_to_matrix(six).numpy()


def binding(model: NeMFModel, skeleton: Skeleton, rig: Rig = "auto") -> RigBinding:
    """The binding of ``skeleton`` (a user's rig) to the model's skeleton through ``rig``; RigMapError
    (a 422 in the service) lists the model joints it leaves unmapped."""
    rig_map = resolve_rig(skeleton, model.skeleton, "auto" if rig is None else rig)
    return bind(skeleton, model.skeleton, rig_map, reference_pose(model))


def motion_on_model(model: NeMFModel, motion: Motion, rig: Rig = "auto") -> tuple[Motion, RigBinding, Motion]:
    """(the motion on the model's skeleton in metres at its own rate, the binding that maps results
    back, the user's motion as bound). Its lengths are checked for their units on the user's rig first
    (UnitsError): the binding scales the root by the rigs' leg lengths, which would hide a motion in
    centimetres declared as metres.

    A motion whose only animated bone is the child of a static root (a placeholder root above the hips
    that carries no motion, such as the raw dataset's ``joint_Root``, with the hips' position channels)
    is bound without that root: its results come without it too. Any other animated bone length is
    refused (TaskInputError)."""
    if motion.joint_translations is not None and is_static_root(motion):
        motion = drop_root(motion)
    if motion.joint_translations is not None:
        raise TaskInputError(
            "the motion animates bone lengths (non-root position channels); NeMF needs rigid bones"
        )
    check_motion_lengths(motion)
    bound = binding(model, motion.skeleton, rig)
    return bound.to_model(motion).to_units("m"), bound, motion
