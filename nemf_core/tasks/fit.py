"""Fitting the single-motion NeMF to one motion of any skeleton and length, and rendering it at any fps."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nemf_core.errors import TaskInputError
from nemf_core.features.channels import POSITION, ROTATION
from nemf_core.features.representation import (
    forward_difference,
    integrate_root_velocity,
    local_features,
    motion_from_tensors,
    motion_tensors_from_outputs,
)
from nemf_core.model.field import clip_times
from nemf_core.model.single import SingleMotionField, bands_for_length
from nemf_core.motion.kinematics import positions_from_global_rotations
from nemf_core.motion.motion import Motion
from nemf_core.motion.ops import resampled_frames
from nemf_core.optimization.engine import ProgressCallback
from nemf_core.optimization.stopping import stop_point
from nemf_core.rotations import geodesic_distance, quat_to_matrix, sixd_to_matrix


@dataclass(frozen=True)
class FitConfig:
    """500 iterations per 32 frames (the supplement's rule), Adam with cosine decay."""

    iterations_per_32_frames: int = 500
    max_iterations: int = 20000
    lr: float = 1e-3
    width: int = 256
    layers: int = 6
    lambda_rot: float = 1.0
    lambda_ori: float = 1.0
    lambda_pos: float = 10.0
    lambda_vel: float = 1.0
    lambda_trans: float = 1.0
    seed: int = 0

    def iterations_for(self, num_frames: int) -> int:
        return min(self.max_iterations, max(1, round(self.iterations_per_32_frames * num_frames / 32)))


def fit_motion(
    motion: Motion,
    fps: float | None = None,
    iterations: int | None = None,
    config: FitConfig = FitConfig(),
    callback: ProgressCallback | None = None,
    should_stop=None,
) -> Motion:
    """Overfit a single-motion field to ``motion`` and render it over the same span at ``fps``.
    ``should_stop`` is checked before every iteration and the rendering: TaskStopped once it says stop
    (``optimization.stopping``)."""
    if motion.joint_translations is not None:
        raise TaskInputError("the motion animates bone lengths; the motion field needs rigid bones")
    if motion.num_frames < 2:
        raise TaskInputError("fitting needs at least 2 frames")
    torch.manual_seed(config.seed)
    units = motion.skeleton.units
    m = motion.to_units("m")
    sk = m.skeleton
    T, J = m.num_frames, sk.num_joints
    local_R = quat_to_matrix(torch.from_numpy(m.rotations)).float()
    root = torch.from_numpy(m.root_positions).float()
    offsets = torch.as_tensor(sk.offsets, dtype=torch.float32)
    feats = local_features(local_R, offsets, sk.parents, m.fps)  # (T, J, 15)
    G_true = sixd_to_matrix(feats[..., ROTATION])
    P_true = feats[..., POSITION]
    vel_true = forward_difference(root, m.fps, dim=0)
    net = SingleMotionField(J, bands_for_length(T), config.width, config.layers)
    n_iter = iterations if iterations is not None else config.iterations_for(T)
    opt = torch.optim.Adam(net.parameters(), lr=config.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(n_iter, 1), eta_min=config.lr * 0.01)
    t = clip_times(T, T)
    for it in range(n_iter):
        stop_point(should_stop, "optimization")
        out = net(t)
        G = sixd_to_matrix(out["rot6"])
        G = torch.cat([torch.eye(3).expand_as(G[:, :1]), G[:, 1:]], dim=1)
        pos = positions_from_global_rotations(G, offsets, sk.parents)
        trans = integrate_root_velocity(out["velocity"], out["height"], m.fps, sk.up_axis, root[0])
        loss = (
            config.lambda_rot * geodesic_distance(G[:, 1:], G_true[:, 1:]).mean()
            + config.lambda_ori * geodesic_distance(sixd_to_matrix(out["root6"]), local_R[:, 0]).mean()
            + config.lambda_pos * (pos - P_true).abs().mean()
            + config.lambda_vel * (out["velocity"] - vel_true).abs().mean()
            + config.lambda_trans * (trans - root).abs().mean()
        )
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if callback is not None:
            callback(it + 1, n_iter, float(loss.detach()))
    stop_point(should_stop, "rendering")
    out_fps = fps or m.fps
    with torch.no_grad():
        frames = resampled_frames(T, m.fps, out_fps)  # the input's span, no extrapolation
        out = {k: v[:frames] for k, v in net(clip_times(T, T, step=m.fps / out_fps)).items()}
        trans = integrate_root_velocity(out["velocity"], out["height"], out_fps, sk.up_axis, root[0])
        local, root_pos = motion_tensors_from_outputs(out["rot6"], out["root6"], trans, sk.parents)
    return motion_from_tensors(local, root_pos, sk, out_fps).to_units(units)


__all__ = ["FitConfig", "fit_motion"]
