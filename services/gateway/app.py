"""The FastAPI app: wiring only; each resource's routes live in routes/."""

from __future__ import annotations

import copy
import hmac
import re
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException

from services.gateway.deps import GatewayState
from services.gateway.routes import dashboard, health, live, memory, metrics, robots, tasks

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
BEARER = "bearer"  # the security scheme's name in the document

# The OpenAPI links from POST /tasks's 202: the task's record, its events, and cancelling it.
TASK_LINKS = (
    ("GetTask", "get_task_tasks__task_id__get", "the task's record"),
    ("TaskEvents", "task_events_tasks__task_id__events_get", "the task's events, then its result"),
    ("CancelTask", "cancel_task_tasks__task_id__delete", "cancel the task"),
)


def create_app(state: GatewayState) -> FastAPI:
    app = FastAPI(title="FrankenBot", version="0.1.0", description="Submit tabletop manipulation tasks to FrankenBot.")
    app.state.gateway = state
    app.include_router(tasks.router)
    app.include_router(health.router)
    app.include_router(memory.router)
    app.include_router(metrics.routes(state))
    app.include_router(robots.router)
    app.include_router(live.router)
    app.include_router(dashboard.router)
    dashboard.mount_static(app)
    key = state.settings.api_key

    default_openapi = app.openapi

    def base_document() -> dict[str, Any]:
        """The document, built once: every $ref resolves, the links, the bearer scheme where a key is set."""
        if app.openapi_schema is None:
            doc = default_openapi()
            doc.setdefault("components", {}).setdefault("schemas", {}).update(tasks.body_schemas())
            accepted = doc["paths"]["/tasks"]["post"]["responses"]["202"]
            accepted["links"] = {
                name: {"operationId": op, "parameters": {"task_id": "$response.body#/id"}, "description": what}
                for name, op, what in TASK_LINKS
            }
            for operations in doc["paths"].values():
                for method, op in operations.items():
                    if "requestBody" in op:
                        op["responses"].setdefault("400", {"description": "the body is not JSON"})
                    if key is not None and method.upper() not in SAFE_METHODS:
                        op["security"] = [{BEARER: []}]
                        op["responses"]["401"] = {"description": "no Authorization: Bearer header with the API key"}
            if key is not None:
                doc["components"]["securitySchemes"] = {
                    BEARER: {"type": "http", "scheme": "bearer", "description": "the gateway's FB_API_KEY"}
                }
            app.openapi_schema = doc
        return app.openapi_schema

    def openapi() -> dict[str, Any]:
        """The document, with what the robots announced written in as the values a task may name."""
        doc = copy.deepcopy(base_document())
        announced(doc["components"]["schemas"], state)
        return doc

    app.openapi = openapi  # type: ignore[method-assign]

    @app.middleware("http")
    async def options_and_key(request: Request, call_next: Any) -> Response:
        """OPTIONS answers 204 with every method the path has, from the OpenAPI document (routes are one per
        method, and the router alone would answer 405 naming the first route's). With FB_API_KEY set, a request
        that changes something needs it as a bearer token."""
        if request.method == "OPTIONS":
            for template, operations in base_document()["paths"].items():
                if re.fullmatch(re.sub(r"\{[^}/]+\}", "[^/]+", template), request.url.path):
                    methods = {m.upper() for m in operations} | {"OPTIONS"}
                    return Response(status_code=204, headers={"Allow": ", ".join(sorted(methods))})
        elif key is not None and request.method not in SAFE_METHODS and not authorized(request, key):
            return JSONResponse(
                status_code=401,
                content={"error": "this gateway needs its API key: send the header 'Authorization: Bearer <key>'"},
                headers={"WWW-Authenticate": "Bearer"},
            )
        return await call_next(request)  # type: ignore[no-any-return]

    @app.exception_handler(RequestValidationError)
    async def readable_validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors())
        return JSONResponse(status_code=422, content={"error": problems})

    @app.exception_handler(HTTPException)
    async def readable_http(_: Request, exc: HTTPException) -> JSONResponse:
        return JSONResponse(status_code=exc.status_code, content={"error": str(exc.detail)}, headers=exc.headers)

    return app


def authorized(request: Request, key: str) -> bool:
    """Whether the request carries `Authorization: Bearer <key>` (compared in constant time)."""
    scheme, _, token = request.headers.get("authorization", "").partition(" ")
    return scheme.lower() == "bearer" and hmac.compare_digest(token.strip().encode(), key.encode())


def announced(schemas: dict[str, Any], state: GatewayState) -> None:
    """Write the robots, scenes, anomaly types and skills announced so far into the task body's schemas as the
    values they may take (nothing announced yet: any string)."""

    def limit(schema: dict[str, Any], values: set[str]) -> None:
        if not values:
            return
        target = next((s for s in schema.get("anyOf", []) if s.get("type") == "string"), schema)
        target["enum"] = sorted(values)

    task, scene, inject = schemas["TaskCreate"], schemas["SceneSpec"], schemas["InjectSpec"]
    limit(task["properties"]["robot"], set(state.robots))
    limit(scene["properties"]["name"], {name for sim in state.sims.values() for name in sim.scenes})
    limit(inject["properties"]["type"], {kind for sim in state.sims.values() for kind in sim.anomalies})
