"""Typed model configurations. A config is saved inside every checkpoint, so the file alone rebuilds the model.

Named configs: ``paper`` (the sizes of the NeMF paper and supplement) and ``default`` (chosen by
measurement to train well within about 90 minutes on a 2-core CPU; see
docs/results/models.md#the-bundled-model-and-how-its-config-was-chosen), and ``tiny`` for tests.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the NeMF networks (docs/method.md section 2).

    Local encoder: skeleton-conv residual blocks, channels *per joint* after each block (the input has
    15), temporal kernel ``encoder_kernel`` with stride 2, neighbour distance ``neighbour_distance``.
    Root encoder: 1D-conv residual blocks with these channel counts, stride 2.
    Decoder: ``decoder_layers`` Linear-LayerNorm-ReLU layers of ``decoder_width``; the local head reads
    layer ``local_head_after`` and the last ``global_layers`` layers also see z_g.
    GMP: skeleton-conv blocks (channels per joint, kernel ``gmp_kernel``, distance 1, stride 1), each
    followed by a skeleton pooling when ``gmp_pool`` (24 -> 14 -> 9 -> 7 joints on SMPL, as the released
    code), then 1D-conv blocks with ``gmp_conv_channels`` and kernel ``gmp_conv_kernel`` (default:
    ``gmp_kernel``), then the output layer: a 1x1 convolution (``gmp_out_kernel`` 1), or a kernel
    ``gmp_out_kernel`` convolution plus a 1x1 shortcut, without norm or activation (the released code's
    last block, 15).
    """

    clip_length: int = 128
    fps: float = 30.0
    z_local: int = 1024
    z_global: int = 256
    encoder_channels: tuple[int, ...] = (30, 60, 120, 240)
    encoder_kernel: int = 4
    neighbour_distance: int = 2
    root_encoder_channels: tuple[int, ...] = (128, 256, 512, 512)
    decoder_width: int = 1024
    decoder_layers: int = 11
    local_head_after: int = 8
    global_layers: int = 3
    pe_bands: int = 7
    gmp_skeleton_channels: tuple[int, ...] = (30, 60, 120)
    gmp_conv_channels: tuple[int, ...] = (512, 256, 256, 128)
    gmp_kernel: int = 15
    gmp_conv_kernel: int | None = None
    gmp_pool: bool = False
    """Skeleton pooling after each GMP skeleton block (False in configs saved before the field existed)."""
    gmp_out_kernel: int = 1
    """Temporal kernel of the GMP's output layer (odd); above 1 the layer also has a 1x1 shortcut."""
    integrated: bool = False
    """The supplement's integrated model (section 1.1): the field's global head also predicts the root's
    velocity and height (integrated like the GMP's), the root encoder also reads them, and no GMP is
    used. An ablation: the paper reports it slides in in-betweening."""

    def __post_init__(self) -> None:
        blocks = len(self.encoder_channels)
        if self.clip_length % (2**blocks):
            raise ValueError(
                f"clip_length {self.clip_length} must be divisible by 2^{blocks} (encoder strides)"
            )
        if len(self.root_encoder_channels) != blocks:
            raise ValueError("root_encoder_channels needs one entry per local encoder block")
        if not 1 <= self.local_head_after <= self.decoder_layers - self.global_layers:
            raise ValueError("local_head_after must come before the layers that see z_g")
        if self.gmp_out_kernel < 1 or self.gmp_out_kernel % 2 == 0:
            raise ValueError(f"gmp_out_kernel must be odd and positive, got {self.gmp_out_kernel}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown model config fields {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


@dataclass(frozen=True)
class TrainConfig:
    """Optimization settings (docs/method.md section 3)."""

    epochs: int = 1000
    batch_size: int = 16
    lr: float = 1e-4
    weight_decay: float = 1e-4
    lambda_rot: float = 1.0
    lambda_ori: float = 1.0
    lambda_pos: float = 10.0
    lambda_kl: float = 1e-5
    kl_floor: float = 1e-7
    kl_cycle_epochs: int = 50
    kl_ramp_fraction: float = 0.5
    gmp_lambda_vel: float = 1.0
    gmp_lambda_trans: float = 1.0
    gmp_lambda_height: float = 1.0
    gmp_lambda_contact: float = 0.5
    bf16: bool | None = False
    """bfloat16 autocast: True or False, or None for bfloat16 where the CPU has bfloat16 hardware
    (``nemf_core.cpu.use_bf16``; on a GPU, None is True). ``train`` records the choice it made."""
    seed: int = 0
    mirror: bool = False
    """Train on every clip and its left/right mirror image (``training.data.mirrored_clips``)."""
    patience: int | None = None
    """Stop after this many epochs without a better validation loss (None: run all epochs)."""

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        return cls(**d)


PAPER = ModelConfig(gmp_conv_channels=(512, 256, 128), gmp_pool=True, gmp_out_kernel=15)
"""The paper's sizes, as the authors' released networks (``configs/application.yaml`` and
``configs/gmp.yaml``): the GMP pools the skeleton after each of its three skeleton blocks (30/60/120
channels per joint, kernel 15; 24 -> 14 -> 9 -> 7 joints on SMPL, 840 channels into the 1D blocks),
then 1D blocks 512 -> 256 -> 128 and a kernel-15 output block with a 1x1 shortcut. Checkpoints saved
under the earlier ``paper`` sizes (no pooling, 512/256/256/128 and a 1x1 head) keep those: their saved
config lacks the two GMP fields and names its own channels."""
DEFAULT = ModelConfig(
    z_local=256,
    z_global=64,
    encoder_channels=(16, 32, 64, 128),
    root_encoder_channels=(32, 64, 128, 128),
    decoder_width=384,
    gmp_skeleton_channels=(8, 16),
    gmp_kernel=7,
    gmp_conv_channels=(128, 64, 64, 32),
    gmp_conv_kernel=15,
)
"""The bundled model's sizes. The GMP runs in every TTO iteration, so it is cut to two narrow skeleton
blocks (kernel 7) before kernel-15 1D blocks: a receptive field of 69 frames at about a third of the
cost of the first bundle's GMP (16/32/32 channels per joint, 128/128/64/64, kernel 15 throughout)."""

TINY = ModelConfig(
    z_local=16,
    z_global=8,
    encoder_channels=(4, 8, 8, 8),
    root_encoder_channels=(8, 8, 8, 8),
    decoder_width=32,
    gmp_skeleton_channels=(4, 4, 4),
    gmp_conv_channels=(16, 16, 16, 16),
    gmp_kernel=5,
)
"""For tests and smoke runs only: trains in seconds, learns little."""

MODEL_CONFIGS: dict[str, ModelConfig] = {"paper": PAPER, "default": DEFAULT, "tiny": TINY}
TRAIN_CONFIGS: dict[str, TrainConfig] = {
    "paper": TrainConfig(),
    "default": TrainConfig(epochs=150, bf16=None),  # bfloat16 where the CPU has it
    "tiny": TrainConfig(epochs=2, batch_size=4),
}


def model_config(name: str) -> ModelConfig:
    try:
        return MODEL_CONFIGS[name]
    except KeyError:
        raise ValueError(f"unknown model config {name!r}; known: {sorted(MODEL_CONFIGS)}") from None
