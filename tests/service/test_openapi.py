from service.app import create_app
from service.settings import Settings


def test_openapi_documents_every_error_status_in_problem_format(tmp_path):
    spec = create_app(Settings(database=str(tmp_path / "j.sqlite3"))).openapi()
    for kind in ("reconstruct", "inbetween", "sample", "interpolate", "compose", "fit"):
        responses = spec["paths"][f"/v1/{kind}"]["post"]["responses"]
        assert {"202", "401", "413", "422", "429", "503"} <= set(responses)
        assert "application/problem+json" in responses["422"]["content"]
    result = spec["paths"]["/v1/jobs/{job_id}/result"]["get"]["responses"]
    assert {"404", "409"} <= set(result)
