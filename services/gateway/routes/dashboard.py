"""GET /: the dashboard, one page that loads nothing but what the gateway serves from static/ (no build step, no
CDN). It follows the gateway's Server-Sent Events: GET /events, the selected task's events, the robot's camera."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, FastAPI
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

STATIC = Path(__file__).resolve().parent.parent / "static"

router = APIRouter(include_in_schema=False)  # a page, not part of the API the document describes


@router.get("/")
async def dashboard() -> FileResponse:
    return FileResponse(STATIC / "index.html", media_type="text/html", headers={"Cache-Control": "no-cache"})


def mount_static(app: FastAPI) -> None:
    """The page's script, style sheet and the like, at /static/."""
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
