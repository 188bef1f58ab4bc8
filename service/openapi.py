"""The OpenAPI document as the service answers: every error an operation can give, each an
RFC 9457 problem document (application/problem+json), not FastAPI's default JSON 422 alone."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from service import bodies
from service.problems import PROBLEM_JSON
from service.schemas import Problem

ERRORS = {
    "401": "no X-API-Key header, or an unknown key",
    "403": "the key may not use this route (the admin API needs the admin key)",
    "404": "no such resource in the caller's fleet",
    "409": "conflicts with what is stored (see the detail)",
    "413": "request body over METAFOLLOWER_MAX_BODY_BYTES (also while streaming)",
    "422": "a field breaks a rule (the schema's, or one checked at run time: dt, caps)",
    "429": "over the key's rate limit; retry after Retry-After seconds",
    "503": "no verified model is loaded",
}
# Conflicts beyond the generic ones: (method, path) → what the 409 means.
CONFLICTS = {
    ("post", "/v1/drivers/{driver_id}/events"): "an event_id stored with other content",
    ("post", "/v1/drivers/{driver_id}/adapt"): "the driver has no stored events to adapt on",
    ("get", "/v1/drivers/{driver_id}/style"): "the driver has no stored events",
    ("get", "/v1/drivers/{driver_id}/style.png"): "the driver has no stored events",
    ("post", "/v1/admin/models"): "the version is registered with other weights",
    ("post", "/v1/admin/models/{version}/activate"): "the artifact on disk fails verification",
}


def _statuses(method: str, path: str, op: dict[str, Any]) -> dict[str, str]:
    out: dict[str, str] = {}
    if not path.startswith("/v1/"):
        return out
    out["401"] = ERRORS["401"]
    if path.startswith("/v1/admin/"):
        out["403"] = ERRORS["403"]
    else:
        out["429"] = ERRORS["429"]
        out["503"] = ERRORS["503"]
    if "{" in path:
        out["404"] = ERRORS["404"]
    if (method, path) in CONFLICTS:
        out["409"] = CONFLICTS[(method, path)]
    if "requestBody" in op:
        out["413"] = ERRORS["413"]
    if "requestBody" in op or op.get("parameters"):
        out["422"] = ERRORS["422"]
    return out


def document(app: FastAPI) -> dict[str, Any]:
    """The app's OpenAPI document with its error answers declared (cached on the app)."""
    if app.openapi_schema is not None:
        return app.openapi_schema
    doc = get_openapi(
        title=app.title,
        version=app.version,
        summary=app.summary,
        description=app.description,
        routes=app.routes,
    )
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    for name, model in bodies.DECLARED.items():  # bodies parsed by service.bodies
        schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
        for sub, sub_schema in schema.pop("$defs", {}).items():
            schemas.setdefault(sub, sub_schema)
        schemas[name] = schema
    problem = Problem.model_json_schema(ref_template="#/components/schemas/{model}")
    schemas.update(problem.pop("$defs", {}))
    schemas["Problem"] = problem
    content = {PROBLEM_JSON: {"schema": {"$ref": "#/components/schemas/Problem"}}}
    for path, ops in doc.get("paths", {}).items():
        for method, op in ops.items():
            responses = op.setdefault("responses", {})
            for status, description in _statuses(method, path, op).items():
                responses.setdefault(status, {"description": description})
            for status, response in responses.items():
                if status.startswith(("4", "5")):
                    response["content"] = content
    for unused in ("HTTPValidationError", "ValidationError"):
        schemas.pop(unused, None)
    app.openapi_schema = doc
    return doc


def install(app: FastAPI) -> None:
    app.openapi = lambda: document(app)  # type: ignore[method-assign]
