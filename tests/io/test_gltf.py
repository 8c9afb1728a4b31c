"""Binary glTF output: the Khronos validator accepts every file, and the file read back with pygltflib
(skin, rest pose, animation) poses the joints where forward kinematics puts them, in metres, Y up."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pygltflib
import pytest
import torch

from nemf_core.io import gltf, load_motion, save_motion
from nemf_core.io.bvh import load as load_bvh
from nemf_core.io.formats import check_output_path
from nemf_core.model.checkpoint import DEFAULT_CHECKPOINT, read_metadata
from nemf_core.motion.axes import to_up_axis
from nemf_core.motion.kinematics import motion_global_positions
from nemf_core.motion.motion import Motion
from nemf_core.motion.skeleton import Skeleton
from nemf_core.rotations import euler_to_matrix, matrix_to_quat
from tests.io.gltf_validator import assert_valid, reports

BVH_FIXTURES = ["mixamo4_orders.bvh", "chain3_zxy.bvh", "animated_translation.bvh"]
CAPSULE_VERTICES = 2 + 2 * gltf.CAPSULE_RINGS * gltf.CAPSULE_SEGMENTS


def smooth_motion(skeleton: Skeleton, frames: int = 24, seed: int = 0) -> Motion:
    """Random smooth rotations (sums of slow sines, up to ~70 degrees per axis) and a drifting root."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None, None] / 30.0
    amp, freq, phase = (
        rng.uniform(lo, hi, (1, skeleton.num_joints, 3)) for lo, hi in ((0, 70), (0.2, 2), (0, 6))
    )
    angles = torch.from_numpy(amp * np.sin(2 * math.pi * freq * t + phase))
    quats = matrix_to_quat(euler_to_matrix(angles, "ZXY", degrees=True)).numpy()
    root = skeleton.offsets[0] + np.cumsum(rng.normal(0, 0.01, (frames, 3)), axis=0)
    return Motion(skeleton=skeleton, rotations=quats, root_positions=root, fps=30)


def model_motion() -> Motion:
    return smooth_motion(Skeleton.from_dict(read_metadata(DEFAULT_CHECKPOINT)["skeleton"]))


def cases(fixtures_dir) -> dict[str, Motion]:
    out = {name: load_bvh(fixtures_dir / name) for name in BVH_FIXTURES}
    out["model"] = model_motion()
    out["model z-up inches"] = to_up_axis(out["model"], "z").to_units("in")
    return out


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> dict[str, tuple[Motion, pygltflib.GLTF2, dict]]:
    """Each case's motion, its .glb read back by pygltflib, and its validator report (one node run)."""
    folder = tmp_path_factory.mktemp("glb")
    motions = cases(Path(__file__).resolve().parents[1] / "fixtures")
    paths = []
    for i, motion in enumerate(motions.values()):
        paths.append(folder / f"case{i}.glb")
        gltf.save(motion, paths[-1])
    found = reports(paths)
    return {
        name: (motion, pygltflib.GLTF2.load_from_bytes(path.read_bytes()), rep)
        for (name, motion), path, rep in zip(motions.items(), paths, found)
    }


CASES = [*BVH_FIXTURES, "model", "model z-up inches"]


def accessor(doc: pygltflib.GLTF2, index: int) -> np.ndarray:
    """Accessor ``index`` of a GLB as an (count, components) array (4x4 matrices as 16 columns)."""
    acc = doc.accessors[index]
    view = doc.bufferViews[acc.bufferView]
    dtype = {
        pygltflib.FLOAT: np.float32,
        pygltflib.UNSIGNED_BYTE: np.uint8,
        pygltflib.UNSIGNED_SHORT: np.uint16,
        pygltflib.UNSIGNED_INT: np.uint32,
    }[acc.componentType]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc.type]
    start = view.byteOffset + acc.byteOffset
    data = np.frombuffer(doc.binary_blob(), dtype=dtype, count=acc.count * width, offset=start)
    return data.reshape(acc.count, width)


def channels(doc: pygltflib.GLTF2) -> dict[tuple[int, str], np.ndarray]:
    """(node, path) -> (T, 3 or 4) keyframe values of the first animation."""
    anim = doc.animations[0]
    return {
        (c.target.node, c.target.path): accessor(doc, anim.samplers[c.sampler].output).astype(np.float64)
        for c in anim.channels
    }


def xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def node_worlds(doc: pygltflib.GLTF2, frame: int | None) -> dict[int, np.ndarray]:
    """4x4 world matrices of every node under the scene, in the rest pose (``frame`` None) or posed by the
    animation's keyframe ``frame``."""
    keys = channels(doc) if frame is not None else {}
    worlds: dict[int, np.ndarray] = {}
    todo = [(n, np.eye(4)) for n in doc.scenes[doc.scene].nodes]
    while todo:
        n, parent = todo.pop()
        node = doc.nodes[n]
        local = np.eye(4)
        if node.matrix is not None:
            local = np.array(node.matrix, dtype=np.float64).reshape(4, 4).T
        rotation = keys.get((n, "rotation"))
        q = rotation[frame] if rotation is not None else (node.rotation or [0, 0, 0, 1])
        local[:3, :3] = xyzw_to_matrix(np.asarray(q, dtype=np.float64))
        translation = keys.get((n, "translation"))
        local[:3, 3] = translation[frame] if translation is not None else (node.translation or [0, 0, 0])
        worlds[n] = parent @ local
        todo += [(c, worlds[n]) for c in node.children]
    return worlds


def gltf_space(motion: Motion) -> Motion:
    return to_up_axis(motion.to_units("m"), "y")


@pytest.mark.parametrize("name", CASES)
def test_the_validator_reports_no_errors(written, name):
    assert_valid(written[name][2])
    info = written[name][2]["info"]
    assert info["animationCount"] == 1 and info["hasSkins"] and info["generator"] == "nemf"


@pytest.mark.parametrize("name", CASES)
def test_joints_names_and_the_root_channel_are_the_motion_in_metres_y_up(written, name):
    motion, doc, _ = written[name]
    expected = gltf_space(motion)
    sk = motion.skeleton
    skin = doc.skins[0]
    assert skin.joints == list(range(sk.num_joints))
    assert [doc.nodes[j].name for j in skin.joints] == list(sk.names)
    keys = channels(doc)
    np.testing.assert_allclose(keys[(0, "translation")], expected.root_positions, atol=1e-5)
    assert {p for (_, p) in keys} <= {"rotation", "translation"}
    assert sum(p == "rotation" for (_, p) in keys) == sk.num_joints
    for (_, path), values in keys.items():
        assert len(values) == motion.num_frames
        if path == "rotation":
            np.testing.assert_allclose(np.linalg.norm(values, axis=1), 1.0, atol=1e-6)
            assert ((values[1:] * values[:-1]).sum(axis=1) >= 0).all()  # sign-continuous


@pytest.mark.parametrize("name", CASES)
def test_posed_nodes_sit_where_forward_kinematics_puts_the_joints(written, name):
    motion, doc, _ = written[name]
    sk = motion.skeleton
    expected = motion_global_positions(gltf_space(motion), include_end_sites=True)
    if name == "model z-up inches":  # and the original Y-up metres motion, turned back
        expected_original = motion_global_positions(model_motion(), include_end_sites=True)
        np.testing.assert_allclose(expected, expected_original, atol=1e-9)
    end_nodes = list(range(sk.num_joints, sk.num_joints + len(sk.end_sites)))
    assert all(" End Site" in doc.nodes[n].name for n in end_nodes)
    for frame in sorted({0, motion.num_frames // 2, motion.num_frames - 1}):
        worlds = node_worlds(doc, frame)
        got = np.array([worlds[n][:3, 3] for n in [*range(sk.num_joints), *end_nodes]])
        np.testing.assert_allclose(got, expected[frame], atol=1e-4)


@pytest.mark.parametrize("name", CASES)
def test_inverse_bind_matrices_undo_the_rest_pose(written, name):
    motion, doc, _ = written[name]
    skin = doc.skins[0]
    ibm = accessor(doc, skin.inverseBindMatrices).astype(np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)
    rest = node_worlds(doc, None)
    for j, node in enumerate(skin.joints):
        np.testing.assert_allclose(ibm[j] @ rest[node], np.eye(4), atol=1e-6)
    rest_positions = gltf.rest_world_positions(gltf_space(motion).skeleton.offsets, motion.skeleton.parents)
    np.testing.assert_allclose(
        [rest[n][:3, 3] for n in skin.joints], rest_positions, atol=1e-6
    )  # the rest pose is the skeleton's


def test_the_mesh_is_a_rigidly_skinned_capsule_per_bone_at_the_scene_root(written):
    motion, doc, _ = written["model"]
    sk = motion.skeleton
    mesh_nodes = [n for n, node in enumerate(doc.nodes) if node.mesh is not None]
    assert len(mesh_nodes) == 1 and mesh_nodes[0] in doc.scenes[0].nodes
    node = doc.nodes[mesh_nodes[0]]
    assert node.skin == 0 and node.translation is None and node.rotation is None and node.matrix is None
    prim = doc.meshes[node.mesh].primitives[0]
    attrs = prim.attributes
    positions, normals = accessor(doc, attrs.POSITION), accessor(doc, attrs.NORMAL)
    joints, weights = accessor(doc, attrs.JOINTS_0), accessor(doc, attrs.WEIGHTS_0)
    carried = [p for p, _ in sk.edges()]  # the model's End Sites have no length: no capsules
    assert not np.abs(sk.end_sites).any()
    assert len(positions) == len(carried) * CAPSULE_VERTICES
    assert doc.accessors[attrs.JOINTS_0].componentType == pygltflib.UNSIGNED_BYTE
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0)
    assert (joints[:, 1:] == 0).all() and (weights[:, 1:] == 0).all()
    acc = doc.accessors[attrs.POSITION]
    assert acc.min == positions.min(axis=0).tolist() and acc.max == positions.max(axis=0).tolist()
    carriers = joints[::CAPSULE_VERTICES, 0].tolist()
    assert carriers == carried
    assert len(accessor(doc, prim.indices)) % 3 == 0


def test_times_are_frames_over_fps_with_bounds(tmp_path):
    motion = model_motion()
    doc = pygltflib.GLTF2.load_from_bytes(gltf.to_glb(motion, fps=60))
    sampler = doc.animations[0].samplers[0]
    times = accessor(doc, sampler.input)[:, 0]
    np.testing.assert_array_equal(times, (np.arange(motion.num_frames) / 60).astype(np.float32))
    acc = doc.accessors[sampler.input]
    assert acc.min == [0.0] and acc.max == [float(times[-1])]
    assert sampler.interpolation == "LINEAR" and doc.animations[0].name == "nemf"
    assert doc.asset.generator == "nemf" and doc.asset.version == "2.0"
    with pytest.raises(ValueError, match="fps"):
        gltf.to_glb(motion, fps=0)


def test_capsules_are_closed_outward_and_end_at_their_joints():
    a, b = np.array([0.1, 0.2, 0.3]), np.array([0.4, -0.2, 0.5])
    pos, normal, tris = gltf.capsule(a, b, 0.05)
    assert len(pos) == CAPSULE_VERTICES and len(tris) == 4 * gltf.CAPSULE_RINGS * gltf.CAPSULE_SEGMENTS
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0)
    face = np.cross(pos[tris[:, 1]] - pos[tris[:, 0]], pos[tris[:, 2]] - pos[tris[:, 0]])
    assert (np.linalg.norm(face, axis=1) > 1e-8).all()  # no degenerate triangles
    assert ((face * normal[tris].mean(axis=1)).sum(axis=1) > 0).all()  # counter-clockwise from outside
    edges = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all()  # closed: every edge joins two triangles
    axis = (b - a) / np.linalg.norm(b - a)
    along = (pos - a) @ axis
    assert along.min() == pytest.approx(0.0, abs=1e-12)
    assert along.max() == pytest.approx(np.linalg.norm(b - a))


def _still(skeleton: Skeleton, frames: int = 2) -> Motion:
    J = skeleton.num_joints
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (frames, J, 1))
    return Motion(skeleton=skeleton, rotations=quats, root_positions=np.zeros((frames, 3)), fps=30)


def test_zero_length_bones_get_no_capsule_and_a_boneless_rig_gets_a_sphere(tmp_path):
    offsets = [[0, 1, 0], [0, 10, 0], [0, 0, 0], [5, 0, 0]]  # the second bone has no length
    sk = Skeleton(names=("a", "b", "c", "d"), parents=(-1, 0, 1, 2), offsets=offsets, units="cm")
    lone = Skeleton(names=("only",), parents=(-1,), offsets=[[0, 0, 0]], units="m")
    paths = [tmp_path / "zero.glb", tmp_path / "lone.glb", tmp_path / "empty.glb"]
    gltf.save(_still(sk), paths[0])
    gltf.save(_still(lone), paths[1])
    gltf.save(_still(sk, frames=0), paths[2])  # no frames: the rig in its rest pose, no animation
    for rep in reports(paths):
        assert_valid(rep)
    docs = [pygltflib.GLTF2.load_from_bytes(p.read_bytes()) for p in paths]
    counts = [doc.accessors[doc.meshes[0].primitives[0].attributes.POSITION].count for doc in docs]
    assert counts == [2 * CAPSULE_VERTICES, CAPSULE_VERTICES, 2 * CAPSULE_VERTICES]
    assert [len(doc.animations) for doc in docs] == [1, 1, 0]


def test_save_motion_writes_glb_and_load_motion_refuses_it(tmp_path, fixtures_dir):
    path = tmp_path / "chain.GLB"
    save_motion(load_bvh(fixtures_dir / "chain3_zxy.bvh"), path)
    assert path.read_bytes()[:4] == b"glTF"
    with pytest.raises(ValueError, match=r"\.glb files are written, not read"):
        load_motion(path)
    assert check_output_path(path) == ".glb"
    with pytest.raises(ValueError, match=r"\.fbx"):
        check_output_path(tmp_path / "x.fbx")
