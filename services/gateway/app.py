"""The FastAPI app: wiring only; each resource's routes live in routes/."""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from services.gateway.deps import GatewayState
from services.gateway.routes import health, memory, tasks


def create_app(state: GatewayState) -> FastAPI:
    app = FastAPI(title="FrankenBot", version="0.1.0", description="Submit tabletop manipulation tasks to FrankenBot.")
    app.state.gateway = state
    app.include_router(tasks.router)
    app.include_router(health.router)
    app.include_router(memory.router)

    @app.exception_handler(RequestValidationError)
    async def readable_validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors())
        return JSONResponse(status_code=422, content={"error": problems})

    return app
