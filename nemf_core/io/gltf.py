"""Motions as binary glTF 2.0 (``.glb``): a skinned rig that any glTF viewer plays. Writing only.

What the file holds (glTF is Y up, metres, right-handed; a motion is converted to that first, with
``Motion.to_units("m")`` and ``axes.to_up_axis(motion, "y")``):

- One node per joint, named as the joint, parented as the skeleton; its rest translation is the joint's
  offset and its rest rotation the identity (the skeleton's rest pose). Each End Site is a child node
  (``"<joint> End Site"``, numbered when a joint has several) that is not a skin joint.
- A skin whose joints are the joint nodes, in joint order, with inverse bind matrices: the inverse of each
  joint's rest world matrix (a translation, the rest pose having no rotations).
- One mesh, one primitive: a low-poly capsule (``CAPSULE_SEGMENTS`` around, ``CAPSULE_RINGS`` rings per
  cap) per bone, from each joint to each child and End Site, skinned rigidly to the bone's parent joint.
  Bones shorter than ``MIN_BONE_LENGTH`` get none; a rig with no bone at all gets a sphere on its root,
  so that there is always something to see. A bone whose length animates (``joint_translations``) keeps
  its rest length: the skin is rigid. The mesh node sits untransformed at the scene root, as the
  specification recommends for skinned meshes.
- One animation (``name``, default ``"nemf"``), LINEAR, keyframe ``k`` at ``k / fps`` seconds: a rotation
  channel per joint (xyzw, glTF's order, normalized and sign-continuous), a translation channel for the
  root (its world positions) and for every joint whose translation animates. A motion of no frames has no
  animation, only the rig in its rest pose.

The container (GLB header and chunks) is pygltflib's; accessor data is packed here with numpy, each block
4-byte aligned, one buffer view per accessor.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pygltflib
import torch

from nemf_core.motion.axes import to_up_axis
from nemf_core.motion.motion import Motion
from nemf_core.rotations import quat_make_continuous, quat_normalize

GENERATOR = "nemf"
CAPSULE_SEGMENTS = 8
"""Vertices around a capsule."""
CAPSULE_RINGS = 2
"""Rings of vertices in each hemispherical cap, the equator included (the pole is one more vertex)."""
BONE_RADIUS_RATIO = 0.1
"""A capsule's radius as a fraction of its bone's length, at most ``MAX_BONE_RADIUS``."""
MAX_BONE_RADIUS = 0.03
"""Metres: the radius of long bones' capsules."""
MIN_BONE_LENGTH = 1e-6
"""Metres: shorter bones get no capsule (their triangles would be degenerate)."""
MARKER_RADIUS = 0.05
"""Metres: the radius of the sphere on the root of a rig without bones."""
TRANSLATION_TOLERANCE = 1e-9
"""Metres: a joint translation further than this from its offset on some frame gets a channel."""
BONE_COLOR = (0.8, 0.8, 0.8, 1.0)


def capsule(
    a: np.ndarray,
    b: np.ndarray,
    radius: float,
    segments: int = CAPSULE_SEGMENTS,
    rings: int = CAPSULE_RINGS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A closed capsule from point ``a`` (3,) to point ``b`` (3,) (its ends touch them), of ``radius``.

    The length ``|b - a|`` must be at least ``2 * radius``; ``a == b`` gives a sphere of ``radius``
    centred there. Returns (positions (V, 3), unit normals (V, 3), triangles (F, 3) vertex indices,
    counter-clockwise seen from outside), V = 2 + 2 * rings * segments, F = 4 * rings * segments.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    axis = b - a
    length = float(np.linalg.norm(axis))
    w = axis / length if length > 0 else np.array([0.0, 1.0, 0.0])
    u = np.cross(w, [1.0, 0.0, 0.0] if abs(w[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(w, u)  # (u, v, w) right-handed
    centre_a, centre_b = (a, b) if length == 0 else (a + radius * w, b - radius * w)
    # latitudes from the pole at a (-pi/2) to the pole at b (+pi/2); each cap has its own equator ring
    lat_a = np.linspace(-math.pi / 2, 0.0, rings + 1)[1:]
    lat_b = np.linspace(0.0, math.pi / 2, rings + 1)[:-1]
    theta = 2 * math.pi * np.arange(segments) / segments
    around = np.cos(theta)[:, None] * u + np.sin(theta)[:, None] * v  # (S, 3)
    normals = [-w]
    centres = [centre_a]
    for lat, centre in [(x, centre_a) for x in lat_a] + [(x, centre_b) for x in lat_b]:
        normals.append(math.cos(lat) * around + math.sin(lat) * w)
        centres.append(np.broadcast_to(centre, (segments, 3)))
    normals.append(w)
    centres.append(centre_b)
    normal = np.vstack(normals)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    position = np.vstack(centres) + radius * normal
    return position, normal, _capsule_triangles(segments, 2 * rings)


def _capsule_triangles(segments: int, num_rings: int) -> np.ndarray:
    """(F, 3) triangles of a capsule whose vertices are: pole, ``num_rings`` rings of ``segments``, pole."""
    k = np.arange(segments)
    nxt = (k + 1) % segments
    last = 1 + num_rings * segments
    tris = [np.stack([np.zeros_like(k), 1 + nxt, 1 + k], axis=1)]  # the fan around the first pole
    for i in range(num_rings - 1):
        lo, hi = 1 + i * segments, 1 + (i + 1) * segments
        tris.append(np.stack([lo + k, lo + nxt, hi + nxt], axis=1))
        tris.append(np.stack([lo + k, hi + nxt, hi + k], axis=1))
    top = 1 + (num_rings - 1) * segments
    tris.append(np.stack([top + k, top + nxt, np.full_like(k, last)], axis=1))
    return np.vstack(tris)


def rest_world_positions(offsets: np.ndarray, parents: tuple[int, ...]) -> np.ndarray:
    """(J, 3) joint positions in the rest pose (identity rotations): each joint's offsets summed along
    its chain, the root's included."""
    world = np.array(offsets, dtype=np.float64)
    for j in range(1, len(parents)):
        world[j] += world[parents[j]]
    return world


class _Packer:
    """Accessor data for one GLB buffer: each array becomes a buffer view and an accessor of ``gltf``."""

    _COMPONENTS = {
        np.dtype(np.float32): pygltflib.FLOAT,
        np.dtype(np.uint8): pygltflib.UNSIGNED_BYTE,
        np.dtype(np.uint16): pygltflib.UNSIGNED_SHORT,
        np.dtype(np.uint32): pygltflib.UNSIGNED_INT,
    }
    _TYPES = {1: pygltflib.SCALAR, 3: pygltflib.VEC3, 4: pygltflib.VEC4, 16: pygltflib.MAT4}

    def __init__(self, gltf: pygltflib.GLTF2) -> None:
        self.gltf = gltf
        self.blob = bytearray()

    def add(self, data: np.ndarray, target: int | None = None, bounds: bool = False) -> int:
        """Append ``data`` (N,) or (N, C) (C = 3, 4 or 16, a MAT4 as its 16 column-major entries), of a
        dtype glTF has, as an accessor; ``bounds`` writes its per-component min and max. Returns the
        accessor's index."""
        data = np.ascontiguousarray(data)
        columns = 1 if data.ndim == 1 else data.shape[1]
        self.gltf.bufferViews.append(
            pygltflib.BufferView(buffer=0, byteOffset=len(self.blob), byteLength=data.nbytes, target=target)
        )
        self.blob += data.astype(data.dtype.newbyteorder("<"), copy=False).tobytes()
        self.blob += b"\0" * (-len(self.blob) % 4)
        accessor = pygltflib.Accessor(
            bufferView=len(self.gltf.bufferViews) - 1,
            componentType=self._COMPONENTS[data.dtype],
            count=len(data),
            type=self._TYPES[columns],
        )
        if bounds:
            flat = data.reshape(len(data), columns)
            accessor.min = [_number(x) for x in flat.min(axis=0)]
            accessor.max = [_number(x) for x in flat.max(axis=0)]
        self.gltf.accessors.append(accessor)
        return len(self.gltf.accessors) - 1


def _number(x) -> float | int:
    """A numpy scalar as the JSON number of the same value (float32 values are exact in float64)."""
    return int(x) if np.issubdtype(type(x), np.integer) else float(x)


def _bones(positions: np.ndarray, motion: Motion) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """``(joint, start, end)`` rest-pose bones (points (3,) in metres): joint to child, joint to End
    Site, each carried by ``joint``."""
    sk = motion.skeleton
    bones = [(p, positions[p], positions[c]) for p, c in sk.edges()]
    bones += [(p, positions[p], positions[p] + e) for p, e in zip(sk.end_site_parents, sk.end_sites)]
    return bones


def _mesh_arrays(
    motion: Motion, positions: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The skinned capsules: positions (V, 3), normals (V, 3), triangles (F, 3) and the joint (V,) that
    carries each vertex."""
    parts = []
    for joint, a, b in _bones(positions, motion):
        length = float(np.linalg.norm(b - a))
        if length >= MIN_BONE_LENGTH:
            parts.append((joint, *capsule(a, b, min(BONE_RADIUS_RATIO * length, MAX_BONE_RADIUS))))
    if not parts:
        parts.append((0, *capsule(positions[0], positions[0], MARKER_RADIUS)))
    verts, norms, tris, joints, base = [], [], [], [], 0
    for joint, p, n, t in parts:
        verts.append(p)
        norms.append(n)
        tris.append(t + base)
        joints.append(np.full(len(p), joint))
        base += len(p)
    return np.vstack(verts), np.vstack(norms), np.vstack(tris), np.concatenate(joints)


def _end_site_names(motion: Motion) -> list[str]:
    """The End Sites' node names, in skeleton order: ``"<joint> End Site"``, numbered from 1 where a joint
    has several."""
    sk = motion.skeleton
    counts = np.bincount(np.asarray(sk.end_site_parents, dtype=int), minlength=sk.num_joints)
    seen = np.zeros(sk.num_joints, dtype=int)
    names = []
    for p in sk.end_site_parents:
        seen[p] += 1
        names.append(f"{sk.names[p]} End Site" + (f" {seen[p]}" if counts[p] > 1 else ""))
    return names


def _add_nodes(gltf: pygltflib.GLTF2, motion: Motion) -> None:
    """Joint nodes 0..J-1 (rest translations the offsets), then the End Site nodes under their joints."""
    sk = motion.skeleton
    for j, name in enumerate(sk.names):
        gltf.nodes.append(pygltflib.Node(name=name, translation=[float(x) for x in sk.offsets[j]]))
    for p, c in sk.edges():
        gltf.nodes[p].children.append(c)
    for name, p, offset in zip(_end_site_names(motion), sk.end_site_parents, sk.end_sites):
        gltf.nodes[p].children.append(len(gltf.nodes))
        gltf.nodes.append(pygltflib.Node(name=name, translation=[float(x) for x in offset]))


def _add_skinned_mesh(gltf: pygltflib.GLTF2, packer: _Packer, motion: Motion) -> int:
    """The skin, the capsule mesh and its node (returned), from the rest pose."""
    sk = motion.skeleton
    rest = rest_world_positions(sk.offsets, sk.parents)
    inverse_bind = np.tile(np.eye(4), (sk.num_joints, 1, 1))
    inverse_bind[:, :3, 3] = -rest
    ibm = packer.add(inverse_bind.transpose(0, 2, 1).reshape(-1, 16).astype(np.float32))  # column-major
    gltf.skins.append(
        pygltflib.Skin(
            name="nemf skeleton", joints=list(range(sk.num_joints)), skeleton=0, inverseBindMatrices=ibm
        )
    )

    positions, normals, triangles, carriers = _mesh_arrays(motion, rest)
    joints = np.zeros((len(positions), 4), dtype=np.uint8 if sk.num_joints <= 256 else np.uint16)
    joints[:, 0] = carriers
    weights = np.zeros((len(positions), 4), dtype=np.float32)
    weights[:, 0] = 1.0
    index_type = np.uint16 if len(positions) < 65535 else np.uint32
    attributes = pygltflib.Attributes(
        POSITION=packer.add(positions.astype(np.float32), pygltflib.ARRAY_BUFFER, bounds=True),
        NORMAL=packer.add(normals.astype(np.float32), pygltflib.ARRAY_BUFFER),
        JOINTS_0=packer.add(joints, pygltflib.ARRAY_BUFFER),
        WEIGHTS_0=packer.add(weights, pygltflib.ARRAY_BUFFER),
    )
    indices = packer.add(triangles.reshape(-1).astype(index_type), pygltflib.ELEMENT_ARRAY_BUFFER)
    gltf.materials.append(
        pygltflib.Material(
            name="nemf bones",
            pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
                baseColorFactor=list(BONE_COLOR), metallicFactor=0.0, roughnessFactor=0.7
            ),
        )
    )
    primitive = pygltflib.Primitive(
        attributes=attributes, indices=indices, material=0, mode=pygltflib.TRIANGLES
    )
    gltf.meshes.append(pygltflib.Mesh(name="nemf bones", primitives=[primitive]))
    gltf.nodes.append(pygltflib.Node(name="nemf bones", mesh=0, skin=0))
    return len(gltf.nodes) - 1


def _animated_translations(motion: Motion) -> dict[int, np.ndarray]:
    """Joint -> (T, 3) local translations, for the root (its world positions) and every joint whose
    translation leaves its offset."""
    out = {0: motion.root_positions}
    if motion.joint_translations is not None:
        moved = np.abs(motion.joint_translations - motion.skeleton.offsets).max(axis=(0, 2))
        out |= {
            j: motion.joint_translations[:, j]
            for j in range(1, len(moved))
            if moved[j] > TRANSLATION_TOLERANCE
        }
    return out


def _add_animation(gltf: pygltflib.GLTF2, packer: _Packer, motion: Motion, fps: float, name: str) -> None:
    """The animation: one LINEAR sampler per channel, all on the same keyframe times (float32 s)."""
    times = packer.add((np.arange(motion.num_frames) / fps).astype(np.float32), bounds=True)
    quats = quat_make_continuous(quat_normalize(torch.from_numpy(motion.rotations)), dim=0).numpy()
    xyzw = quats[..., [1, 2, 3, 0]]
    animation = pygltflib.Animation(name=name)
    outputs = [(j, "rotation", xyzw[:, j]) for j in range(motion.skeleton.num_joints)]
    outputs += [(j, "translation", t) for j, t in _animated_translations(motion).items()]
    for joint, path, values in outputs:
        sampler = pygltflib.AnimationSampler(
            input=times, output=packer.add(values.astype(np.float32)), interpolation=pygltflib.ANIM_LINEAR
        )
        animation.samplers.append(sampler)
        target = pygltflib.AnimationChannelTarget(node=joint, path=path)
        animation.channels.append(
            pygltflib.AnimationChannel(sampler=len(animation.samplers) - 1, target=target)
        )
    gltf.animations.append(animation)


def to_glb(motion: Motion, fps: float | None = None, name: str = "nemf") -> bytes:
    """The motion as GLB bytes (see the module docstring for what they hold).

    fps: keyframe rate in frames per second (default the motion's): keyframe ``k`` plays at ``k / fps`` s.
    name: the animation's name.
    """
    fps = motion.fps if fps is None else float(fps)
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps}")
    motion = to_up_axis(motion.to_units("m"), "y")
    gltf = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0", generator=GENERATOR))
    packer = _Packer(gltf)
    _add_nodes(gltf, motion)
    mesh_node = _add_skinned_mesh(gltf, packer, motion)
    if motion.num_frames:
        _add_animation(gltf, packer, motion, fps, name)
    gltf.scenes.append(pygltflib.Scene(name=name, nodes=[0, mesh_node]))
    gltf.scene = 0
    gltf.buffers.append(pygltflib.Buffer(byteLength=len(packer.blob)))
    gltf.set_binary_blob(bytes(packer.blob))
    return b"".join(gltf.save_to_bytes())


def save(motion: Motion, path: str | Path, fps: float | None = None, name: str = "nemf") -> None:
    """Write the motion as a ``.glb`` file (see :func:`to_glb`)."""
    Path(path).write_bytes(to_glb(motion, fps=fps, name=name))
