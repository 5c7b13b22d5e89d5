"""Contract tests: schemathesis generates requests from the app's own OpenAPI document
(/openapi.json) and checks that no request gets a server error and that every response
matches the schema the document declares for it.

The run-scoped paths get the id of a real finished run (and its circle) so that generated
queries reach the landing code, not just the 404 of an unknown id. WebSockets are not in the
OpenAPI document; they are covered by test_ws.py.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

import jsonschema
import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings
from schemathesis.specs.openapi.checks import response_schema_conformance

from conftest import API, AUTH, make_app, run_to_end

not_a_server_error = schemathesis.checks.not_a_server_error

EXAMPLES = settings(max_examples=6, deadline=None, derandomize=True, database=None,
                    suppress_health_check=list(HealthCheck))


# the app exists at import time: schemathesis builds one test per operation from its schema
# (its lazy `from_fixture` loader does not run under this pytest)
_ROOT = Path(tempfile.mkdtemp(prefix="contract-"))
atexit.register(shutil.rmtree, _ROOT, ignore_errors=True)
APP = make_app(_ROOT)
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@pytest.fixture(scope="module")
def contract_app():
    """APP with its lifespan running and one finished run holding circle c1."""
    with TestClient(APP) as client:
        run = run_to_end(client)
        r = client.put(f"{API}/runs/{run['id']}/circles/c1",
                       json={"x": 6.0, "y": 6.0, "radius": 2.0}, headers=AUTH)
        assert r.status_code == 200
        APP.state.contract_run = run
        yield APP


def _aim(case, app) -> None:
    """Point run-scoped requests at the real run, and mission paths at a real mission half
    of the time (read-only operations only, so the suite's missions stay)."""
    params = case.path_parameters or {}
    if "run_id" in params:
        params["run_id"] = app.state.contract_run["id"]
    if "name" in params and case.method.upper() == "GET" and "/missions/" in case.path \
            and len(str(params["name"])) % 2 == 0:
        params["name"] = "tiny"


@schema.parametrize()
@EXAMPLES
def test_no_server_errors(case, contract_app):
    _aim(case, contract_app)
    case.call_and_validate(headers=AUTH, checks=[not_a_server_error])


def conforms_except_422(ctx, response, case):
    """response_schema_conformance for every status but 422, whose body shape is checked once
    by test_422_bodies_match_the_documented_schema (it would fail every operation alike)."""
    if response.status_code == 422:
        return None
    return response_schema_conformance(ctx, response, case)


@schema.parametrize()
@EXAMPLES
def test_responses_match_the_documented_schemas(case, contract_app):
    _aim(case, contract_app)
    case.call_and_validate(headers=AUTH, checks=[conforms_except_422])


def test_422_bodies_match_the_documented_schema(contract_app):
    """Every operation documents 422 as FastAPI's HTTPValidationError
    ({"detail": [{"loc", "msg", "type"}]}); the bodies the app sends must match it."""
    with TestClient(contract_app) as client:
        doc = client.get("/openapi.json").json()
        rid = contract_app.state.contract_run["id"]
        samples = {
            "body validation": client.post(f"{API}/runs/{rid}/landing-query",
                                           json={"x": 0, "y": 0, "radius": -1}, headers=AUTH),
            "invalid name": client.put(f"{API}/runs/{rid}/circles/a.b",
                                       json={"x": 0, "y": 0, "radius": 1}, headers=AUTH),
            "invalid mission": client.post(f"{API}/missions", json={"name": "m", "yaml": "- a"},
                                           headers=AUTH),
        }
    operation = {"body validation": ("/runs/{run_id}/landing-query", "post"),
                 "invalid name": ("/runs/{run_id}/circles/{circle_id}", "put"),
                 "invalid mission": ("/missions", "post")}
    problems = []
    for label, r in samples.items():
        assert r.status_code == 422, label
        path, method = operation[label]
        declared = doc["paths"][API + path][method]["responses"]["422"]
        body_schema = declared["content"]["application/json"]["schema"]
        validator = jsonschema.Draft202012Validator(
            {**body_schema, "components": doc["components"]})
        errors = [e.message for e in validator.iter_errors(r.json())]
        if errors:
            problems.append(f"{label}: {r.json()} -> {errors[0]}")
    assert not problems, "\n".join(problems)


def test_openapi_document_lists_every_route(contract_app):
    with TestClient(contract_app) as client:
        doc = client.get("/openapi.json").json()
    paths = doc["paths"]
    expected = {
        f"{API}/health": {"get"}, f"{API}/schemas/messages": {"get"},
        f"{API}/missions": {"get", "post"}, f"{API}/missions/{{name}}": {"get", "put", "delete"},
        f"{API}/missions/{{name}}/plan": {"get"}, f"{API}/missions/{{name}}/prior": {"get"},
        f"{API}/runs": {"get", "post"}, f"{API}/runs/{{run_id}}": {"get"},
        f"{API}/runs/{{run_id}}/control": {"post"},
        f"{API}/runs/{{run_id}}/landing-query": {"post"},
        f"{API}/runs/{{run_id}}/circles": {"get"},
        f"{API}/runs/{{run_id}}/circles/{{circle_id}}": {"get", "put", "delete"},
        f"{API}/runs/{{run_id}}/map": {"get"}, f"{API}/runs/{{run_id}}/map.json": {"get"},
        f"{API}/logs": {"get", "post"}, f"{API}/logs/{{name}}": {"get"},
        f"{API}/viewer": {"get"}, f"{API}/viewer/{{run_id}}": {"put"},
        f"{API}/runs/{{run_id}}/behaviour": {"get"},
        f"{API}/runs/{{run_id}}/emergency": {"post"}, f"{API}/runs/{{run_id}}/target": {"put"},
    }
    assert {p: set(ops) for p, ops in paths.items()} == expected
    assert doc["info"]["title"] == "Landing station"
