"""The dataset build on real Bandai Namco files (a few, copied to a temporary folder, never to the repo)."""

import tarfile

import numpy as np
import pytest

from nemf_core.data.build import BuildConfig, build_dataset
from nemf_core.data.dataset import DatasetFolder
from nemf_core.data.stats import load_sequences, table

pytestmark = pytest.mark.real_data


@pytest.fixture(scope="module")
def real_subset(bandai_data, tmp_path_factory):
    """The first 16 BVH files of the archive in a temporary folder, and the dataset built from them."""
    folder = tmp_path_factory.mktemp("bandai_subset")
    with tarfile.open(bandai_data / "bandai-namco-motion.tar.xz", mode="r:xz") as archive:
        count = 0
        for member in archive:
            if member.isfile() and member.name.endswith(".bvh"):
                (folder / member.name.replace("/", "__")).write_bytes(archive.extractfile(member).read())
                count += 1
                if count == 16:
                    break
    out = tmp_path_factory.mktemp("bandai_built")
    report = build_dataset(folder, out, BuildConfig(jobs=1), progress=False)
    return report, DatasetFolder(out)


def test_every_real_file_builds_without_skips(real_subset):
    report, ds = real_subset
    assert report.skipped == [] and len(ds.manifest["files"]) == 16


def test_real_skeleton_is_rooted_at_hips_in_metres(real_subset):
    _, ds = real_subset
    sk = ds.skeleton
    assert sk.num_joints == 21 and sk.names[0] == "Hips" and sk.units == "m" and sk.up_axis == "y"
    assert ds.profile.contact_joints == ("Foot_L", "Toes_L", "Foot_R", "Toes_R")
    ankle, toe = ds.profile.standing_heights[:2]
    assert 0.06 < ankle < 0.09 and toe < 0.01  # the ankle joint sits about 7.5 cm above the toes


def test_real_clips_have_plausible_heights_speeds_and_contacts(real_subset):
    _, ds = real_subset
    pieces = [ds.clips(s) for s in ("train", "val", "test") if ds.clips(s)["local"].shape[0]]
    assert pieces, "no full clip in the subset"
    for clips in pieces:
        h = np.asarray(clips["root_height"])
        assert 0.7 < h.mean() < 1.1  # hips about 0.93 m up
        speed = np.linalg.norm(np.asarray(clips["root_velocity"])[..., [0, 2]], axis=-1)
        assert speed.max() < 6.0
        contacts = np.asarray(clips["contacts"]).mean()
        assert contacts > 0.1  # the first files are bows and greetings: feet mostly planted


def test_stats_table_counts_the_real_sequences(real_subset):
    _, ds = real_subset
    rows = dict(table(load_sequences(ds.path), "content"))
    assert rows["Total motion sequences"] == "16"
