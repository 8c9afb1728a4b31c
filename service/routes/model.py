"""``GET /v1/model``: the loaded checkpoint's skeleton, frame rate, clip length, config, data and license."""

from __future__ import annotations

from fastapi import APIRouter

from service.problems import error_responses
from service.state import LoadedDep

router = APIRouter(tags=["model"])


@router.get("/model", responses=error_responses(401, 503))
def model_info(state: LoadedDep) -> dict:
    """Skeleton (joint names, parents, offsets in ``units``, up axis, End Sites, Euler orders), fps,
    clip length in frames, the model config, training data provenance and license."""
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
        "fps": meta.get("fps"),
        "clip_length": meta.get("clip_length"),
        "config": meta.get("config"),
        "data": meta.get("data"),
        "license": meta.get("license"),
        "metrics": meta.get("metrics"),
        "created": meta.get("created"),
        "commit": meta.get("commit"),
    }
