"""schemathesis against /openapi.json: a few hundred generated requests over every operation;
no 5xx, and every response (status, content type, headers, body) matches the documented schema."""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings as hsettings

from app.api import create_app
from app.api.settings import ApiSettings
from worker.embedded import EmbeddedWorkers


@pytest.fixture(scope="module")
def fuzz_env(tmp_path_factory):
    s = ApiSettings(data_dir=tmp_path_factory.mktemp("fuzz"), workers=1, health_timeout_s=2.0)
    app = create_app(s)
    workers = EmbeddedWorkers(s, use_threads=True)
    workers.start()
    _, key = app.state.service.store.create_key("fuzz")
    yield app, key
    # generated requests may be large valid jobs: stop them before the workers
    store = app.state.service.store
    for job_id in store.unfinished_jobs():
        store.cancel_job(job_id)
    workers.stop()
    app.state.service.close()


def test_every_operation_conforms_to_its_schema(fuzz_env):
    app, key = fuzz_env
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) >= 12
    calls = 0
    for op in operations:

        @given(case=op.as_strategy())
        @hsettings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck), database=None)
        def check(case):
            nonlocal calls
            calls += 1
            # cross-field rules (radial depth <= diameter, stop > start, ...) are not expressible
            # in JSON Schema, so a schema-valid body may rightly get 422: that check is excluded.
            # /healthz answers its documented 503 when the generated jobs keep every worker busy
            # past its timeout: there, a 5xx is the right answer (its schema is still checked)
            excluded = [schemathesis.checks.positive_data_acceptance]
            if op.path == "/healthz":
                excluded.append(schemathesis.checks.not_a_server_error)
            case.call_and_validate(headers={"X-API-Key": key}, excluded_checks=excluded)

        check()
    assert calls >= 200
