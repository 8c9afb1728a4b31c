"""``GET /v1/model``: the loaded checkpoint's skeleton, frame rate, clip length, config, data and license
(and the server's CPU kind), without the file system paths of the machine that trained it (``service.redaction``). ``GET /v1/rigs``:
the rig presets a request's skeleton may be mapped by."""

from __future__ import annotations

from fastapi import APIRouter

from service.problems import error_responses
from service.redaction import without_paths
from service.state import LoadedDep

router = APIRouter(tags=["model"])
SHOWN = (
    "fps",
    "clip_length",
    "config",
    "data",
    "license",
    "metrics",
    "created",
    "commit",
    "parts",
    "inbetween",
)


@router.get("/model", responses=error_responses(401, 503))
def model_info(state: LoadedDep) -> dict:
    """Skeleton (joint names, parents, offsets in ``units``, up axis, End Sites, Euler orders), fps,
    clip length in frames, the model config, training data provenance (names, archives and adapters, any
    path reduced to its last part) and license, the model's parts (``keyframe_encoder`` and
    ``latent_prior`` where present) and the in-betweening settings chosen for its keyframe encoder; and
    ``cpu``: the server's CPU kind (``nemf_core.cpu``: model, isa, whether it has bfloat16 hardware)."""
    from nemf_core.cpu import cpu_features

    meta, sk = state.metadata, state.skeleton
    return {
        "skeleton": {
            "joints": list(sk.names),
            "parents": list(sk.parents),
            "offsets": sk.offsets.tolist(),
            "units": sk.units,
            "up_axis": sk.up_axis,
            "end_sites": sk.to_dict().get("end_sites", []),
            "euler_orders": list(sk.euler_orders),
        },
        **without_paths({name: meta.get(name) for name in SHOWN}),
        "cpu": cpu_features().as_dict(),
    }


@router.get("/rigs", responses=error_responses(401, 503))
def rigs(state: LoadedDep) -> dict:
    """The rig presets a motion's skeleton is recognised as (``rig: "auto"``) or may be named by
    (``rig: "<name>"``): for each, its description and the joint names it maps to each model joint,
    first preferred (matched case-insensitively after any ``namespace:`` prefix). A request's ``rig`` may
    also be an object ``{model joint: your joint}`` over the recognised preset."""
    from nemf_core.rig import PRESETS

    return {
        "model_joints": list(state.skeleton.names),
        "presets": [
            {
                "name": p.name,
                "description": p.description,
                "joints": {m: list(c) for m, c in p.candidates.items()},
            }
            for p in PRESETS.values()
        ],
        "map_format": {"Hips": "<your root joint>", "Spine": "<your first spine joint>"},
    }
