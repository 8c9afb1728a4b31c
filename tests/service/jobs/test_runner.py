import pytest

from nemf_core.errors import MotionFormatError
from nemf_core.io import json_motion
from nemf_core.optimization.stopping import TaskStopped
from service.jobs import runner
from service.jobs.runner import run_job
from service.jobs.spec import job_spec, json_source
from tests.service.conftest import motion_doc
from tests.spies import counted


def test_a_reconstruct_spec_gives_one_json_motion_and_reports_progress(model):
    seen = []
    spec = job_spec("reconstruct", {"motion": json_source(motion_doc(30))}, {"iterations": 2})
    result = run_job(model, spec, lambda i, n, loss: seen.append((i, n)), lambda: False)
    motion = json_motion.from_dict(result["motion"])
    assert motion.num_frames == 30 and motion.skeleton.names == model.skeleton.names
    assert seen == [(1, 2), (2, 2)]


def test_a_sample_spec_gives_count_motions(model):
    result = run_job(model, job_spec("sample", {}, {"count": 2, "seed": 1}), None, None)
    assert len(result["motions"]) == 2


def test_should_stop_ends_the_optimization_early_with_no_result(model):
    seen = []
    spec = job_spec("reconstruct", {"motion": json_source(motion_doc(30))}, {"iterations": 50})
    with pytest.raises(TaskStopped, match="optimization"):
        run_job(model, spec, lambda i, n, loss: seen.append(i), lambda: len(seen) >= 3)
    assert seen == [1, 2, 3]


@pytest.mark.parametrize(
    "owner, name", [(runner, "predicted_contacts"), (json_motion, "to_dict")], ids=["contacts", "encoding"]
)
def test_a_stop_while_the_result_is_built_raises_before_the_next_motion(model, monkeypatch, owner, name):
    """Three samples: a stop after the first one's contacts (or its JSON document) ends the job there,
    with no result, instead of building the other two."""
    built = counted(monkeypatch, owner, name)
    spec = job_spec("sample", {}, {"count": 3, "seed": 1, "out_units": "m", "out_up_axis": "z"})
    with pytest.raises(TaskStopped):
        run_job(model, spec, None, lambda: len(built) >= 1)
    assert len(built) == 1


def test_bad_input_raises_the_core_error_naming_the_field(model):
    doc = motion_doc(10)
    doc["rotations"][2][1] = [0, 0, 0, 0]
    with pytest.raises(MotionFormatError, match=r"motion\.rotations\[2\]\[1\]"):
        run_job(model, job_spec("reconstruct", {"motion": json_source(doc)}, {}), None, None)


def test_results_carry_the_gmps_contacts_on_the_results_rig_and_readers_ignore_them(model):
    import numpy as np

    from nemf_core.tasks.contacts import predicted_contacts

    spec = job_spec("reconstruct", {"motion": json_source(motion_doc(30))}, {"iterations": 1, "fps": 60})
    doc = run_job(model, spec, None, None)["motion"]
    motion = json_motion.from_dict(doc)  # the extra key is ignored
    contacts = doc["contacts"]
    assert contacts["joints"] == list(model.profile.contact_joints)
    p = np.asarray(contacts["probability"])
    assert p.shape == (motion.num_frames, len(model.profile.contact_joints)) and motion.fps == 60
    assert ((p >= 0) & (p <= 1)).all()
    expected = predicted_contacts(model, motion).probability
    np.testing.assert_allclose(p, expected, atol=1e-3)  # rounded to 3 decimals
    sampled = run_job(model, job_spec("sample", {}, {"count": 2, "seed": 1}), None, None)["motions"]
    assert all(len(m["contacts"]["probability"]) == 128 for m in sampled)


def test_fit_results_carry_no_contacts(model):
    spec = job_spec("fit", {"motion": json_source(motion_doc(30))}, {"iterations": 2})
    assert "contacts" not in run_job(model, spec, None, None)["motion"]
