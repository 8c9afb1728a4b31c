"""Shared fixtures: the hand-written BVH fixtures folder and the real Bandai Namco data (optional)."""

from __future__ import annotations

import os
import tarfile
from pathlib import Path

import pytest

ARCHIVE_NAME = "bandai-namco-motion.tar.xz"


def pytest_configure(config: pytest.Config) -> None:
    """Torch on one thread in the test process: on a 2-core machine two threads collapse (5-16x slower)
    whenever anything else runs, a server or worker the test started included. A test that needs two
    threads sets them itself."""
    import torch

    torch.set_num_threads(1)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Tests that read the real dataset are slow too: ``-m "not slow"`` leaves them out."""
    for item in items:
        if item.get_closest_marker("real_data") is not None:
            item.add_marker(pytest.mark.slow)


NUM_REAL_BVH = 3


@pytest.fixture
def fixtures_dir() -> Path:
    """Folder of the hand-written BVH fixtures."""
    return Path(__file__).resolve().parent / "fixtures"


@pytest.fixture(scope="session")
def bandai_data() -> Path:
    """Folder of the Bandai Namco dataset: $NEMF_BANDAI_DATA, else ../shared/data/bandai-namco-motion
    beside the repository. Skips the test when the folder or its archive is missing."""
    default = Path(__file__).resolve().parents[2] / "shared/data/bandai-namco-motion"
    folder = Path(os.environ.get("NEMF_BANDAI_DATA", default))
    if not folder.is_dir():
        pytest.skip(f"Bandai Namco data folder not found: {folder} (set NEMF_BANDAI_DATA)")
    if not (folder / ARCHIVE_NAME).is_file():
        pytest.skip(f"{ARCHIVE_NAME} not found in {folder} (set NEMF_BANDAI_DATA)")
    return folder


@pytest.fixture(scope="session")
def bandai_bvh_texts(bandai_data: Path) -> list[str]:
    """The text of the first few .bvh members of the archive, read straight from the tar.xz."""
    texts: list[str] = []
    with tarfile.open(bandai_data / ARCHIVE_NAME, mode="r:xz") as archive:
        for member in archive:
            if member.isfile() and member.name.endswith(".bvh"):
                texts.append(archive.extractfile(member).read().decode("utf-8"))
                if len(texts) == NUM_REAL_BVH:
                    break
    if not texts:
        pytest.skip(f"no .bvh files in {bandai_data / ARCHIVE_NAME}")
    return texts


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """A dataset folder built from the synthetic corpus (21 training clips, 1 validation clip)."""
    from nemf_core.data.build import BuildConfig, build_dataset
    from tests.data.corpus import write_corpus

    root = tmp_path_factory.mktemp("tiny")
    corpus = write_corpus(root / "corpus", bad=False)
    build_dataset(corpus, root / "data", BuildConfig(jobs=1), progress=False)
    return root / "data"


@pytest.fixture(scope="session")
def tiny_checkpoint(tiny_dataset, tmp_path_factory):
    """A prior and GMP of the ``tiny`` config trained one epoch on ``tiny_dataset``, bundled."""
    from dataclasses import replace

    from nemf_core.model.checkpoint import bundle_checkpoints
    from nemf_core.model.config import TINY, TRAIN_CONFIGS
    from nemf_core.training.trainer import Run, train

    out = tmp_path_factory.mktemp("tiny_model")
    cfg = replace(TRAIN_CONFIGS["tiny"], epochs=1)
    for kind in ("prior", "gmp"):
        train(Run(kind, tiny_dataset, out / kind, TINY, cfg, progress=False))
    return bundle_checkpoints(
        out / "prior" / "best.safetensors", out / "gmp" / "best.safetensors", out / "model.safetensors"
    )


@pytest.fixture(scope="session")
def tiny_feature_ae(tiny_dataset, tmp_path_factory):
    """A ``TINY_FEATURE_AE`` feature auto-encoder trained three epochs on ``tiny_dataset``: (path, summary)."""
    from nemf_apps.fid.model import TINY_FEATURE_AE
    from nemf_apps.fid.training import FeatureAETrainConfig, train_feature_ae

    out = tmp_path_factory.mktemp("feature_ae") / "feature_ae.safetensors"
    summary = train_feature_ae(
        tiny_dataset, out, TINY_FEATURE_AE, FeatureAETrainConfig(epochs=3, batch_size=8, lr=3e-3)
    )
    return out, summary
