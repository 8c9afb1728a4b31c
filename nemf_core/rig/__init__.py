"""Any humanoid rig in and out: rig maps onto the model's skeleton and retargeting both ways.

``resolve_rig`` finds which user joint stands for each model joint (by preset or a user's map),
``bind`` prepares a ``RigBinding`` whose ``to_model`` / ``from_model`` convert motions and whose
``keyframes_to_model`` / ``restore_keys`` carry keyframes over; ``stock`` builds preset rigs for tests.

To bind a rig to a checkpoint's model, call ``nemf_core.tasks.rigs.binding(model, skeleton, rig)``: it
resolves the map and passes the model's mean pose as ``bind``'s ``reference``, as every task and the
service do. ``bind`` without a ``reference`` settles the twist of one-child joints from the rest poses
alone, which for a rig whose rest pose is not the model's (an A-pose, another axis convention) gives
different keys, and worse in-betweenings, than the tasks'.
"""

from nemf_core.rig.presets import PRESETS, Preset, normalize_name
from nemf_core.rig.retarget import RigBinding, bind
from nemf_core.rig.rigmap import RigMap, check_rig_map, load_rig_map, resolve_rig

__all__ = [
    "PRESETS",
    "Preset",
    "RigBinding",
    "RigMap",
    "bind",
    "check_rig_map",
    "load_rig_map",
    "normalize_name",
    "resolve_rig",
]
