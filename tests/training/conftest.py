import pytest

from nemf_core.data.build import BuildConfig, build_dataset
from tests.data.corpus import write_corpus


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """A dataset folder built from the synthetic corpus (21 training clips, 1 validation clip)."""
    root = tmp_path_factory.mktemp("tiny")
    corpus = write_corpus(root / "corpus", bad=False)
    build_dataset(corpus, root / "data", BuildConfig(jobs=1), progress=False)
    return root / "data"
