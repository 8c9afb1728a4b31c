"""Any BVH collection: contact joints found by name, a static root with one child dropped."""

from __future__ import annotations

import re

from nemf_core.adapters.base import DatasetAdapter
from nemf_core.motion.motion import Motion
from nemf_core.motion.ops import drop_root, is_static_root
from nemf_core.motion.profile import ANKLE_CONTACT_HEIGHT, TOE_CONTACT_HEIGHT, SkeletonProfile

_TOE = re.compile(r"toe", re.IGNORECASE)
_ANKLE = re.compile(r"foot|ankle", re.IGNORECASE)


class GenericBVHAdapter(DatasetAdapter):
    """Centimetres and Y up by default; contact joints are those named like toe / foot / ankle."""

    name = "generic"

    def __init__(self, source_units: str = "cm", source_up_axis: str = "y"):
        self.source_units = source_units
        self.source_up_axis = source_up_axis

    def prepare(self, motion: Motion) -> Motion:
        if is_static_root(motion):
            motion = drop_root(motion)
        return motion.to_units("m")

    def profile(self, motion: Motion) -> SkeletonProfile:
        names = motion.skeleton.names
        joints, heights = [], []
        for n in names:
            if _TOE.search(n):
                joints.append(n)
                heights.append(TOE_CONTACT_HEIGHT)
            elif _ANKLE.search(n):
                joints.append(n)
                heights.append(ANKLE_CONTACT_HEIGHT)
        forward = (0.0, 0.0, 1.0) if self.source_up_axis == "y" else (0.0, 1.0, 0.0)
        return SkeletonProfile(tuple(joints), tuple(heights), (0.0,) * len(joints), forward)
