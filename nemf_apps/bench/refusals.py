"""Hostile inputs that the service must refuse at the door, each posted and timed: ``nemf bench service
--hostile refusals=N`` posts every one ``N`` times to each fresh server, before its load steps, and
tables the status, the fields named, the seconds to the answer and the answer's size.

The inputs (issue 27's probe, built on the served model's skeleton from ``GET /v1/model``):

- ``rig-map-250k``: a reconstruction whose ``rig`` maps 250,000 joints the model does not have (4.3 MB;
  the probe's 4.7 MB map got its 422 after 7-10 s, with a 146 MB answer);
- ``rig-map-value-4mb``: a ``rig`` whose one value is a 4 MB name (once echoed into a 16 MB answer);
- ``sample-1024-joints``: one motion at 240 fps as matrices on a 1,024-joint target rig (a 75 kB request
  for 9.4 M values; the probe's 57 MB result took a 91 s job);
- ``sample-16-motions``: sixteen such motions on a 128-joint rig;
- ``interpolate-16-steps``: sixteen steps at 240 fps as matrices between two 30-frame motions on a
  256-joint rig;
- ``inbetween-1000-fps``: keyframes at 1,000 fps over 512 model frames (17,034 frames) on a 1,024-joint
  rig;
- ``end-sites-bvh``, ``end-sites-json``: a skeleton with 100,000 End Sites, as BVH (2.6 MB) and as a
  JSON motion (4.3 MB) (once accepted after 10.6 s, its glb holding a core for 367 s).

A refusal is good when it comes within ``REFUSAL_S`` seconds with an answer under ``ANSWER_BYTES``
(the issue's bounds); an input that is accepted (202) has its job cancelled at once and counts as not
refused.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import httpx

REFUSAL_S = 1.0
ANSWER_BYTES = 64_000
RIG_MAP_ENTRIES = 250_000
MAP_VALUE_CHARS = 4_000_000
END_SITES = 100_000
JSON_TYPE, BVH_TYPE = "application/json", "text/plain"
NAMES = (
    "rig-map-250k",
    "rig-map-value-4mb",
    "sample-1024-joints",
    "sample-16-motions",
    "interpolate-16-steps",
    "inbetween-1000-fps",
    "end-sites-bvh",
    "end-sites-json",
)
"""The inputs of :func:`hostile_inputs`, in order."""


@dataclass(frozen=True)
class HostileInput:
    """One request the service must refuse: ``name``, where it goes and its body."""

    name: str
    path: str
    body: bytes
    content_type: str = JSON_TYPE


# --- rigs and documents on the model's skeleton -----------------------------------------------------


def rig_with_extras(skeleton: dict, extra: int) -> dict:
    """The model's skeleton (``GET /v1/model``'s ``skeleton``: joints, parents, offsets, units, ...) with
    ``extra`` more joints, ``Extra0001``..., leaves under its root, each as long as its first bone, so
    that the rig maps onto the model (by its own joint names) and has ``len(joints) + extra`` joints."""
    joints, parents = list(skeleton["joints"]), list(skeleton["parents"])
    offsets = [list(o) for o in skeleton["offsets"]]
    bone = offsets[1] if len(offsets) > 1 else [0.0, 1.0, 0.0]
    names = [f"Extra{i:04d}" for i in range(1, extra + 1)]
    block = {k: skeleton[k] for k in ("units", "up_axis") if k in skeleton}
    block |= {"joints": joints + names, "parents": parents + [0] * extra, "offsets": offsets + [bone] * extra}
    block["end_sites"] = list(skeleton.get("end_sites", []))
    return block


def motion_document(rig: dict, frames: int, fps: float = 30.0, end_sites: list | None = None) -> dict:
    """A JSON motion of ``frames`` frames of the rest pose on ``rig`` (:func:`rig_with_extras`), with its
    skeleton block (``end_sites``: instead of the rig's)."""
    J = len(rig["joints"])
    skeleton = {k: rig[k] for k in ("parents", "offsets", "up_axis") if k in rig}
    skeleton["end_sites"] = rig.get("end_sites", []) if end_sites is None else end_sites
    return {
        "fps": fps,
        "joints": rig["joints"],
        "units": rig.get("units", "m"),
        "rotation_format": "quat_wxyz",
        "root_positions": [list(rig["offsets"][0])] * frames,
        "rotations": [[[1.0, 0.0, 0.0, 0.0]] * J] * frames,
        "skeleton": skeleton,
    }


def keyframe_document(rig: dict, length: int, fps: float) -> dict:
    """Rest-pose keyframes at the first and last of ``length`` frames at ``fps`` on ``rig``."""
    motion = motion_document(rig, 1)
    key = {"root_position": motion["root_positions"][0], "rotations": motion["rotations"][0]}
    keys = [{"frame": 0} | key, {"frame": length - 1} | key]
    fields = {k: motion[k] for k in ("joints", "units", "skeleton")}
    return fields | {"fps": fps, "length": length, "keyframes": keys}


def end_sites_bvh(skeleton: dict, count: int) -> str:
    """BVH text (centimetres) of two rest frames on the model's skeleton with ``count`` End Sites more on
    its last joint, written unindented (28 bytes each: 100,000 in 2.8 MB)."""
    import numpy as np

    from nemf_core.io import bvh
    from nemf_core.motion.motion import Motion
    from nemf_core.motion.skeleton import Skeleton

    sk = Skeleton.from_dict(skeleton)
    rotations = np.tile([1.0, 0.0, 0.0, 0.0], (2, sk.num_joints, 1))
    lines = bvh.dumps(Motion(sk, rotations, np.tile(sk.offsets[0], (2, 1)), 30.0).to_units("cm")).splitlines()
    at = next(i for i, line in enumerate(lines) if line.split()[-1:] == [sk.names[-1]])
    at = next(i for i in range(at, len(lines)) if lines[i].lstrip().startswith("CHANNELS")) + 1
    ends = ["End Site", "{", "OFFSET 0 1 0", "}"] * count
    return "\n".join(lines[:at] + ends + lines[at:]) + "\n"


def _json(doc: dict) -> bytes:
    return json.dumps(doc, separators=(",", ":")).encode()


def _on_rig(skeleton: dict, joints: int) -> dict:
    """:func:`rig_with_extras` of ``joints`` joints in all."""
    return rig_with_extras(skeleton, joints - len(skeleton["joints"]))


def _rig_inputs(skeleton: dict) -> list[HostileInput]:
    """Rig maps too large to look at, or with a value too large to echo, on a motion of a rig of its own."""
    user = motion_document(_on_rig(skeleton, len(skeleton["joints"]) + 1), 2)
    unknown = {f"j{i:06d}": "Hips" for i in range(RIG_MAP_ENTRIES)}
    huge = {"Hips": "x" * MAP_VALUE_CHARS}
    return [
        HostileInput("rig-map-250k", "/v1/reconstruct", _json({"motion": user, "rig": unknown})),
        HostileInput("rig-map-value-4mb", "/v1/reconstruct", _json({"motion": user, "rig": huge})),
    ]


def _result_inputs(skeleton: dict, model_fps: float) -> list[HostileInput]:
    """Small requests for results of millions of values (frames x joints x motions x values)."""
    large = {"fps": 240, "rotation_format": "matrix"}
    target = motion_document(_on_rig(skeleton, 1024), 1)
    wide = motion_document(_on_rig(skeleton, 128), 1)
    pair = motion_document(_on_rig(skeleton, 256), 30)
    length = 511 * 1000 // int(model_fps) + 1  # 512 frames at the model's rate, at 1,000 fps
    keys = keyframe_document(_on_rig(skeleton, 1024), length, 1000.0)
    return [
        HostileInput("sample-1024-joints", "/v1/sample", _json(large | {"count": 1, "skeleton": target})),
        HostileInput("sample-16-motions", "/v1/sample", _json(large | {"count": 16, "skeleton": wide})),
        HostileInput(
            "interpolate-16-steps", "/v1/interpolate", _json(large | {"a": pair, "b": pair, "steps": 16})
        ),
        HostileInput("inbetween-1000-fps", "/v1/inbetween", _json({"keyframes": keys})),
    ]


def _end_site_inputs(skeleton: dict) -> list[HostileInput]:
    """A skeleton of ``END_SITES`` End Sites, as BVH and as a JSON motion's skeleton block."""
    ends = [{"joint": skeleton["joints"][-1], "offset": [0.0, 0.01, 0.0]}] * END_SITES
    doc = motion_document(_on_rig(skeleton, len(skeleton["joints"]) + 1), 2, end_sites=ends)
    text = end_sites_bvh(skeleton, END_SITES).encode()
    return [
        HostileInput("end-sites-bvh", "/v1/reconstruct?iterations=0", text, BVH_TYPE),
        HostileInput("end-sites-json", "/v1/reconstruct", _json({"motion": doc, "iterations": 0})),
    ]


def hostile_inputs(model: dict) -> list[HostileInput]:
    """The inputs of the module docstring, on ``model`` (the body of ``GET /v1/model``)."""
    skeleton = model["skeleton"]
    return (
        _rig_inputs(skeleton) + _result_inputs(skeleton, model.get("fps", 30.0)) + _end_site_inputs(skeleton)
    )


# --- posting and timing ------------------------------------------------------------------------------


def _fields(r: httpx.Response) -> str:
    """The fields a problem answer names, comma-separated (``-`` for none or another body)."""
    try:
        names = [e.get("field", "?") for e in r.json().get("errors", [])]
    except (ValueError, AttributeError):
        return "-"
    return ", ".join(dict.fromkeys(names)) or "-"


def time_input(http: httpx.Client, item: HostileInput, repeats: int) -> dict:
    """``repeats`` posts of ``item``: the last status and fields, the median and slowest seconds to the
    whole answer, its largest size in bytes, and how many were accepted (their jobs cancelled)."""
    seconds, sizes, accepted = [], [], 0
    for _ in range(repeats):
        start = time.perf_counter()
        r = http.post(item.path, content=item.body, headers={"content-type": item.content_type})
        seconds.append(time.perf_counter() - start)
        sizes.append(len(r.content))
        if r.status_code == 202:
            accepted += 1
            http.delete(f"/v1/jobs/{r.json()['id']}")
    return {
        "refusal": item.name,
        "path": item.path.split("?")[0],
        "request_bytes": len(item.body),
        "status": r.status_code,
        "fields": _fields(r),
        "p50_s": statistics.median(seconds),
        "max_s": max(seconds),
        "answer_bytes": max(sizes),
        "accepted": accepted,
        "posts": repeats,
    }


def time_refusals(
    base_url: str, repeats: int = 1, progress: Callable[[str], None] | None = None
) -> list[dict]:
    """:func:`time_input` of every :func:`hostile_inputs` on the server at ``base_url``, one after
    another on a quiet server."""
    with httpx.Client(base_url=base_url, timeout=600.0) as http:
        items = hostile_inputs(http.get("/v1/model").raise_for_status().json())
        rows = []
        for item in items:
            if progress is not None:
                progress(f"refusal {item.name} ({len(item.body):,} bytes) x {repeats}...")
            rows.append(time_input(http, item, repeats))
    return rows


# --- the table ---------------------------------------------------------------------------------------

COLUMNS = [  # (header, row key, format)
    ("backend", "backend", "{}"), ("workers", "workers", "{}"), ("input", "refusal", "{}"), ("route", "path", "{}"),
    ("request (bytes)", "request_bytes", "{:,}"), ("status", "status", "{}"), ("fields", "fields", "{}"),
    ("p50 (s)", "p50_s", "{:.3f}"), ("max (s)", "max_s", "{:.3f}"), ("answer (bytes)", "answer_bytes", "{:,}"),
    ("accepted", "accepted", "{}"),
]  # fmt: skip


def split_refusals(rows: list[dict]) -> tuple[list[dict], list[dict]]:
    """(the refusal rows, the other rows) of a benchmark's rows."""
    return [r for r in rows if "refusal" in r], [r for r in rows if "refusal" not in r]


def refusal_table(rows: list[dict]) -> list[str]:
    """Markdown lines: one row per input and server."""
    lines = ["| " + " | ".join(h for h, _, _ in COLUMNS) + " |", "|---" * len(COLUMNS) + "|"]
    return lines + [
        "| " + " | ".join(fmt.format(r.get(key, "-")) for _, key, fmt in COLUMNS) + " |" for r in rows
    ]


def refusal_findings(rows: list[dict]) -> list[str]:
    """In words: the inputs refused within ``REFUSAL_S`` with an answer under ``ANSWER_BYTES``, and the
    others with what was wrong."""
    good = [r for r in rows if _refused_well(r)]
    lines = [
        f"refused within {REFUSAL_S:g} s with an answer under {ANSWER_BYTES:,} bytes: {len(good)} of {len(rows)}"
    ]
    for r in (r for r in rows if not _refused_well(r)):
        lines.append(
            f"{r['refusal']}: status {r['status']}, {r['accepted']} of {r['posts']} accepted, slowest "
            f"{r['max_s']:.2f} s, answer {r['answer_bytes']:,} bytes"
        )
    return lines


def _refused_well(row: dict) -> bool:
    return (
        400 <= row["status"] < 500
        and not row["accepted"]
        and row["max_s"] <= REFUSAL_S
        and row["answer_bytes"] < ANSWER_BYTES
    )
