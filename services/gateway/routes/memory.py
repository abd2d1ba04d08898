"""GET /memory/lessons, POST /memory/lessons, POST /memory/lessons/{id}/approve|reject|retire: a person's say on
the lessons memory proposes from failures and replans (only approved lessons reach a prompt); GET /memory/skills:
the skill pool and the templates, with their statistics."""

from __future__ import annotations

from typing import Annotated, Any, TypeVar

from fastapi import APIRouter, Path, Query
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, field_validator

from services.gateway.deps import GatewayState, State
from services.gateway.routes.tasks import NOT_BLANK, problem
from shared.bus import keys
from shared.errors import BusError, BusTimeout, RemoteError
from shared.messages import (
    Lesson,
    LessonAction,
    LessonAdd,
    LessonDecision,
    LessonList,
    LessonQuery,
    LessonStatus,
    Message,
    SkillList,
    SkillsRequest,
)

M = TypeVar("M", bound=Message)

router = APIRouter(prefix="/memory", tags=["memory"])

LessonId = Annotated[int, Path(ge=1, le=2**63 - 1, description="the lesson's id")]  # an SQLite integer

# What the memory service's typed errors become over HTTP; any other error it reports is a 502.
STATUS_OF_ERROR = {"LessonNotFound": 404, "TransitionRefused": 409, "Refused": 422, "bad_request": 422}
ERRORS: dict[int | str, dict[str, Any]] = {
    404: {"description": "no lesson has that id"},
    409: {"description": "the lesson's status does not allow that decision"},
    422: {"description": "a field is missing or empty (the approver's name, the text)"},
    503: {"description": "the memory service did not answer"},
}


class LessonCreate(BaseModel):
    """The body of POST /memory/lessons: a lesson a person adds. With an approver it is approved at once, in the
    approver's name; without one it is proposed, like the lessons memory proposes itself."""

    model_config = ConfigDict(extra="forbid")
    text: str = Field(max_length=500, json_schema_extra=NOT_BLANK, description="the lesson, as a prompt will show it")
    author: str = Field(max_length=100, json_schema_extra=NOT_BLANK, description="the person who adds it")
    approver: str | None = Field(
        default=None, max_length=100, json_schema_extra=NOT_BLANK, description="set: approved at once in this name"
    )
    robot: str | None = Field(default=None, description="the robot it is about; default: every robot")
    trigger: str = Field(default="", max_length=500, description="what went wrong")
    fix: str = Field(default="", max_length=500, description="what fixed it")
    evidence: list[str] = Field(default_factory=list, max_length=100, description="ids of the tasks it comes from")
    note: str = Field(default="", max_length=500, description="the reason for approving it at once")

    @field_validator("text")
    @classmethod
    def _text(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("is empty: say what the robot should keep in mind")
        return v.strip()

    @field_validator("author", "approver")
    @classmethod
    def _person(cls, v: str | None) -> str | None:
        if v is not None and not v.strip():
            raise ValueError("is empty: name the person (leave approver out to propose the lesson)")
        return v.strip() if v is not None else None


class LessonVerdict(BaseModel):
    """The body of POST /memory/lessons/{id}/approve, /reject and /retire."""

    model_config = ConfigDict(extra="forbid")
    approver: str = Field(max_length=100, json_schema_extra=NOT_BLANK, description="the person who decides (required)")
    note: str = Field(default="", max_length=500, description="why")

    @field_validator("approver")
    @classmethod
    def _person(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("is empty: name the person who decides")
        return v.strip()


async def ask(state: GatewayState, key: str, request: Message, reply: type[M]) -> M | JSONResponse:
    """The memory service's answer, or the HTTP problem its error or silence makes."""
    try:
        return await state.bus.query(key, request, reply, state.settings.query_timeout_s)
    except RemoteError as exc:
        return problem(STATUS_OF_ERROR.get(exc.code, 502), exc.message)
    except BusTimeout:
        return problem(503, f"the memory service did not answer within {state.settings.query_timeout_s:g} s")
    except BusError as exc:
        return problem(503, f"the memory service could not be reached: {exc}")


@router.get("/lessons", response_model=list[Lesson], responses={503: ERRORS[503]})
async def list_lessons(
    state: State,
    status: Annotated[LessonStatus | None, Query(description="only the lessons with this status")] = None,
    robot: Annotated[str | None, Query(description="only this robot's lessons (and those for every robot)")] = None,
) -> Any:
    """The lessons, newest first."""
    answer = await ask(state, keys.memory_lessons_list(), LessonQuery(status=status, robot=robot), LessonList)
    return answer if isinstance(answer, JSONResponse) else answer.lessons


@router.post("/lessons", status_code=201, response_model=Lesson, responses={422: ERRORS[422], 503: ERRORS[503]})
async def add_lesson(body: LessonCreate, state: State) -> Any:
    """Add a lesson: approved at once when `approver` is set, else proposed."""
    return await ask(state, keys.memory_lessons_add(), LessonAdd(**body.model_dump()), Lesson)


async def _decide(state: GatewayState, lesson_id: int, action: LessonAction, body: LessonVerdict) -> Any:
    decision = LessonDecision(lesson_id=lesson_id, action=action, approver=body.approver, note=body.note)
    return await ask(state, keys.memory_lessons_decide(), decision, Lesson)


@router.post("/lessons/{lesson_id}/approve", response_model=Lesson, responses=ERRORS)
async def approve_lesson(lesson_id: LessonId, body: LessonVerdict, state: State) -> Any:
    """Approve a proposed (or an earlier rejected) lesson: from now on it reaches prompts."""
    return await _decide(state, lesson_id, "approve", body)


@router.post("/lessons/{lesson_id}/reject", response_model=Lesson, responses=ERRORS)
async def reject_lesson(lesson_id: LessonId, body: LessonVerdict, state: State) -> Any:
    """Reject a proposed lesson: it never reaches a prompt (unless approved later), and the same trouble seen again
    adds to its evidence instead of being proposed again."""
    return await _decide(state, lesson_id, "reject", body)


@router.post("/lessons/{lesson_id}/retire", response_model=Lesson, responses=ERRORS)
async def retire_lesson(lesson_id: LessonId, body: LessonVerdict, state: State) -> Any:
    """Retire an approved lesson that no longer holds: it leaves the prompts for good."""
    return await _decide(state, lesson_id, "retire", body)


@router.get("/skills", response_model=SkillList, responses={503: ERRORS[503]})
async def list_skills(
    state: State,
    templates: Annotated[bool, Query(description="also the templates, with their statistics")] = True,
) -> Any:
    """The skill pool: every version of every learned skill with its statistics (uses, passes, the Wilson lower
    bound, status, source tasks), and the templates memory keeps."""
    return await ask(state, keys.memory_skills(), SkillsRequest(include_templates=templates), SkillList)
