"""The FastAPI app: wiring only; each resource's routes live in routes/."""

from __future__ import annotations

import re
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response

from services.gateway.deps import GatewayState
from services.gateway.routes import health, memory, metrics, tasks


def create_app(state: GatewayState) -> FastAPI:
    app = FastAPI(title="FrankenBot", version="0.1.0", description="Submit tabletop manipulation tasks to FrankenBot.")
    app.state.gateway = state
    app.include_router(tasks.router)
    app.include_router(health.router)
    app.include_router(memory.router)
    app.include_router(metrics.routes(state))

    default_openapi = app.openapi

    def openapi() -> dict[str, Any]:
        """The document with the hand-read POST /tasks body's schemas among its components, so each $ref resolves."""
        if app.openapi_schema is None:
            doc = default_openapi()
            doc.setdefault("components", {}).setdefault("schemas", {}).update(tasks.body_schemas())
            accepted = doc["paths"]["/tasks"]["post"]["responses"]["202"]
            accepted["links"] = {
                name: {"operationId": op, "parameters": {"task_id": "$response.body#/id"}, "description": what}
                for name, op, what in (
                    ("GetTask", "get_task_tasks__task_id__get", "the task's record"),
                    ("TaskEvents", "task_events_tasks__task_id__events_get", "the task's events, then its result"),
                )
            }
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

    @app.middleware("http")
    async def options(request: Request, call_next: Any) -> Response:
        """OPTIONS answers 204 with every method the path has, from the OpenAPI document (routes are one per
        method, and the router alone would answer 405 naming the first route's)."""
        if request.method != "OPTIONS":
            return await call_next(request)  # type: ignore[no-any-return]
        for template, operations in app.openapi()["paths"].items():
            if re.fullmatch(re.sub(r"\{[^}/]+\}", "[^/]+", template), request.url.path):
                methods = {m.upper() for m in operations} | {"OPTIONS"}
                return Response(status_code=204, headers={"Allow": ", ".join(sorted(methods))})
        return await call_next(request)  # type: ignore[no-any-return]

    @app.exception_handler(RequestValidationError)
    async def readable_validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors())
        return JSONResponse(status_code=422, content={"error": problems})

    return app
