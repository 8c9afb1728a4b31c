"""Shared fixtures: the hand-written BVH fixtures folder and the real Bandai Namco data (optional)."""

from __future__ import annotations

import os
import tarfile
from pathlib import Path

import pytest

ARCHIVE_NAME = "bandai-namco-motion.tar.xz"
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
