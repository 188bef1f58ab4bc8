"""Large JSON bodies parsed off the event loop, straight from bytes into the request model.

FastAPI decodes a body with `json.loads` and validates the resulting dicts on the event loop:
a 60 MB upload held it for seconds (every other request, /healthz too, waited) and built the
numbers twice (dicts, then the model). Here pydantic parses the bytes into the model in one
pass (no intermediate dicts), in a worker thread once the body is larger than INLINE_BYTES.
The routes that take such a body declare it in the OpenAPI document through `declare`.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from typing import Any, TypeVar

from fastapi import Request
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from starlette.concurrency import run_in_threadpool

M = TypeVar("M", bound=BaseModel)
INLINE_BYTES = 64 * 1024  # smaller bodies parse faster than a hand-off to a thread costs
DECLARED: dict[str, type[BaseModel]] = {}  # schema name → model, for the OpenAPI document


def parsed(model: type[M]) -> Callable[[Request], Awaitable[M]]:
    """A dependency that returns the request body as `model` (422 as for any body)."""

    async def parse(request: Request) -> M:
        raw = await request.body()
        try:
            if len(raw) > INLINE_BYTES:
                return await run_in_threadpool(model.model_validate_json, raw)
            return model.model_validate_json(raw)
        except ValidationError as e:
            raise RequestValidationError(e.errors(include_url=False)) from None

    return parse


def declare(model: type[BaseModel], *, description: str = "") -> dict[str, Any]:
    """`openapi_extra` for a route whose body `parsed(model)` reads."""
    DECLARED[model.__name__] = model
    return {
        "requestBody": {
            "required": True,
            "description": description,
            "content": {
                "application/json": {"schema": {"$ref": f"#/components/schemas/{model.__name__}"}}
            },
        }
    }
