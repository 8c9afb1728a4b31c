"""Rig presets: the joint names common humanoid rigs give the model's 21 joints.

A preset lists, for every model joint, the user joint names that may stand for it in preference order
(Unreal's chest is the highest ``spine_0N`` present). Names compare by :func:`normalize_name`: case
folded, any namespace prefix up to the last ``:`` or ``|`` dropped, so ``mixamorig:LeftArm``,
``mixamorig1:LeftArm`` and ``Armature|leftarm`` all read ``leftarm``. ``extras`` are other joints the
rig is known to have (extra spine joints, fingers, twist bones); they never map, but count when
telling apart presets that map the same joints (a Mixamo rig also fits the CMU names, but has
``Spine2``, which CMU lacks).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from nemf_core.motion.skeleton import Skeleton

MODEL_JOINTS = (
    "Hips",
    "Spine",
    "Chest",
    "Neck",
    "Head",
    "Shoulder_L",
    "UpperArm_L",
    "LowerArm_L",
    "Hand_L",
    "Shoulder_R",
    "UpperArm_R",
    "LowerArm_R",
    "Hand_R",
    "UpperLeg_L",
    "LowerLeg_L",
    "Foot_L",
    "Toes_L",
    "UpperLeg_R",
    "LowerLeg_R",
    "Foot_R",
    "Toes_R",
)
"""The bundled model's joints, which every preset maps."""

LIMBS = ("Shoulder", "UpperArm", "LowerArm", "Hand", "UpperLeg", "LowerLeg", "Foot", "Toes")
"""The model's sided joints: ``Shoulder_L`` ... ``Toes_R``."""


def normalize_name(name: str) -> str:
    """``name`` as presets compare it: the part after the last ``:`` or ``|``, case folded."""
    return re.split(r"[:|]", name)[-1].casefold()


@dataclass(frozen=True)
class Preset:
    """The joint names of one rig family.

    candidates: model joint -> user joint names that may stand for it, first preferred.
    root: regular expression (full match, on normalized names) for a static root joint the rig may
        have above its hips (Unreal's ``root``, the raw dataset's ``joint_Root``); counts as known.
    extras: other joint names of the rig, known but never mapped.
    """

    name: str
    description: str
    candidates: dict[str, tuple[str, ...]]
    root: str | None = None
    extras: tuple[str, ...] = ()
    _known: frozenset[str] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = {n for options in self.candidates.values() for n in options} | set(self.extras)
        object.__setattr__(self, "_known", frozenset(normalize_name(n) for n in names))

    def match(self, user: Skeleton) -> dict[str, str]:
        """model joint -> user joint for every model joint one of whose candidates ``user`` has (by
        normalized name; the first joint of ``user`` with a name wins when several read the same)."""
        index: dict[str, str] = {}
        for name in user.names:
            index.setdefault(normalize_name(name), name)
        found = {}
        for model_joint, options in self.candidates.items():
            hit = next((index[k] for k in map(normalize_name, options) if k in index), None)
            if hit is not None:
                found[model_joint] = hit
        return found

    def known(self, user: Skeleton) -> int:
        """How many of ``user``'s joints this preset knows by name (candidates, extras, the root)."""
        count = 0
        for name in user.names:
            key = normalize_name(name)
            if key in self._known or (self.root is not None and re.fullmatch(self.root, key)):
                count += 1
        return count


def _sided(templates: dict[str, str]) -> dict[str, tuple[str, ...]]:
    """Both sides of limb name templates: ``{"Hand": "{Side}Hand"}`` -> ``Hand_L: ("LeftHand",)``,
    ``Hand_R: ("RightHand",)``. Placeholders: ``{Side}`` Left, ``{side}`` left, ``{S}`` L, ``{s}`` l."""
    out = {}
    for suffix, side in (("L", "left"), ("R", "right")):
        words = {"Side": side.title(), "side": side, "S": suffix, "s": suffix.lower()}
        for limb, template in templates.items():
            out[f"{limb}_{suffix}"] = (template.format(**words),)
    return out


def _both(*templates: str) -> tuple[str, ...]:
    """Left and right names of each template (placeholders as in :func:`_sided`)."""
    return tuple(
        t.format(Side=side.title(), side=side, S=side[0].upper(), s=side[0])
        for t in templates
        for side in ("left", "right")
    )


_MIXAMO_FINGERS = _both(
    *(
        f"{{Side}}Hand{finger}{k}"
        for finger in ("Thumb", "Index", "Middle", "Ring", "Pinky")
        for k in range(1, 5)
    )
)

PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset(
            "model",
            "the bundled model's own names (Bandai Namco); the raw files' static joint_Root is allowed",
            {
                **{n: (n,) for n in ("Hips", "Spine", "Chest", "Neck", "Head")},
                **_sided({limb: f"{limb}_{{S}}" for limb in LIMBS}),
            },
            root="joint_root",
        ),
        Preset(
            "mixamo",
            "Adobe Mixamo (mixamorig:Hips, Spine, Spine1, Spine2, LeftArm, LeftUpLeg, ...)",
            {
                "Hips": ("Hips",),
                "Spine": ("Spine",),
                "Chest": ("Spine2", "Spine1"),
                "Neck": ("Neck",),
                "Head": ("Head",),
                **_sided(
                    {
                        "Shoulder": "{Side}Shoulder",
                        "UpperArm": "{Side}Arm",
                        "LowerArm": "{Side}ForeArm",
                        "Hand": "{Side}Hand",
                        "UpperLeg": "{Side}UpLeg",
                        "LowerLeg": "{Side}Leg",
                        "Foot": "{Side}Foot",
                        "Toes": "{Side}ToeBase",
                    }
                ),
            },
            extras=("Spine1", "HeadTop_End", *_both("{Side}Toe_End"), *_MIXAMO_FINGERS),
        ),
        Preset(
            "unreal",
            "Unreal Engine mannequin (root, pelvis, spine_01..spine_03 or spine_05, clavicle_l, thigh_l, ...)",
            {
                "Hips": ("pelvis",),
                "Spine": ("spine_01",),
                "Chest": ("spine_05", "spine_04", "spine_03", "spine_02"),
                "Neck": ("neck_01",),
                "Head": ("head",),
                **_sided(
                    {
                        "Shoulder": "clavicle_{s}",
                        "UpperArm": "upperarm_{s}",
                        "LowerArm": "lowerarm_{s}",
                        "Hand": "hand_{s}",
                        "UpperLeg": "thigh_{s}",
                        "LowerLeg": "calf_{s}",
                        "Foot": "foot_{s}",
                        "Toes": "ball_{s}",
                    }
                ),
            },
            root="root",
            extras=(
                "neck_02",
                *_both(
                    "upperarm_twist_01_{s}",
                    "upperarm_twist_02_{s}",
                    "lowerarm_twist_01_{s}",
                    "lowerarm_twist_02_{s}",
                    "thigh_twist_01_{s}",
                    "calf_twist_01_{s}",
                    *(
                        f"{finger}_0{k}_{{s}}"
                        for finger in ("thumb", "index", "middle", "ring", "pinky")
                        for k in (1, 2, 3)
                    ),
                ),
            ),
        ),
        Preset(
            "cmu",
            "CMU motion capture BVH (Hips, LHipJoint, LowerBack, Spine, Spine1, Neck, Neck1, LeftArm, ...)",
            {
                "Hips": ("Hips",),
                "Spine": ("Spine",),
                "Chest": ("Spine1",),
                "Neck": ("Neck",),
                "Head": ("Head",),
                **_sided(
                    {
                        "Shoulder": "{Side}Shoulder",
                        "UpperArm": "{Side}Arm",
                        "LowerArm": "{Side}ForeArm",
                        "Hand": "{Side}Hand",
                        "UpperLeg": "{Side}UpLeg",
                        "LowerLeg": "{Side}Leg",
                        "Foot": "{Side}Foot",
                        "Toes": "{Side}ToeBase",
                    }
                ),
            },
            extras=(
                "LowerBack",
                "Neck1",
                *_both("{S}HipJoint", "{Side}FingerBase", "{Side}HandIndex1", "{S}Thumb"),
            ),
        ),
        Preset(
            "lafan1",
            "Ubisoft LaFAN1 (Hips, Spine, Spine1, Spine2, LeftUpLeg, LeftToe, ...)",
            {
                "Hips": ("Hips",),
                "Spine": ("Spine",),
                "Chest": ("Spine2",),
                "Neck": ("Neck",),
                "Head": ("Head",),
                **_sided(
                    {
                        "Shoulder": "{Side}Shoulder",
                        "UpperArm": "{Side}Arm",
                        "LowerArm": "{Side}ForeArm",
                        "Hand": "{Side}Hand",
                        "UpperLeg": "{Side}UpLeg",
                        "LowerLeg": "{Side}Leg",
                        "Foot": "{Side}Foot",
                        "Toes": "{Side}Toe",
                    }
                ),
            },
            extras=("Spine1",),
        ),
        Preset(
            "smpl",
            "SMPL / SMPL-X body (pelvis, spine1..spine3, left_hip, left_knee, left_collar, left_wrist, ...)",
            {
                "Hips": ("pelvis",),
                "Spine": ("spine1",),
                "Chest": ("spine3",),
                "Neck": ("neck",),
                "Head": ("head",),
                **_sided(
                    {
                        "Shoulder": "{side}_collar",
                        "UpperArm": "{side}_shoulder",
                        "LowerArm": "{side}_elbow",
                        "Hand": "{side}_wrist",
                        "UpperLeg": "{side}_hip",
                        "LowerLeg": "{side}_knee",
                        "Foot": "{side}_ankle",
                        "Toes": "{side}_foot",
                    }
                ),
            },
            extras=("spine2", "jaw", *_both("{side}_hand", "{side}_eye_smplhf")),
        ),
    )
}
"""The presets by name, in the order ``resolve_rig`` tries them (the model's own first)."""

__all__ = ["LIMBS", "MODEL_JOINTS", "PRESETS", "Preset", "normalize_name"]
