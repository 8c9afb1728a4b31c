"""Any humanoid rig in and out: rig maps onto the model's skeleton and retargeting both ways.

``resolve_rig`` finds which user joint stands for each model joint (by preset or a user's map),
``bind`` prepares a ``RigBinding`` whose ``to_model`` / ``from_model`` convert motions and whose
``keyframes_to_model`` / ``restore_keys`` carry keyframes over; ``stock`` builds preset rigs for tests.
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
