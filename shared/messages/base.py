"""The base of every bus payload: a frozen pydantic model with a schema name and version, and their registry."""

from __future__ import annotations

from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Scalar = str | int | float | bool | None

_REGISTRY: dict[str, type[Message]] = {}


class Message(BaseModel):
    """Base of every bus payload. Subclasses set SCHEMA (a unique name) and VERSION."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    SCHEMA: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1

    @classmethod
    def __pydantic_init_subclass__(cls, **kwargs: Any) -> None:
        super().__pydantic_init_subclass__(**kwargs)
        if not cls.SCHEMA:
            raise TypeError(f"{cls.__name__} must set SCHEMA")
        if cls.SCHEMA in _REGISTRY and _REGISTRY[cls.SCHEMA] is not cls:
            raise TypeError(f"schema name {cls.SCHEMA!r} is used twice")
        _REGISTRY[cls.SCHEMA] = cls

    @classmethod
    def schema_id(cls) -> str:
        """Schema name with version, as carried in every sample's attachment."""
        return f"{cls.SCHEMA}/{cls.VERSION}"

    @classmethod
    def json_schema(cls) -> dict[str, Any]:
        """The JSON Schema the recorder registers in MCAP; its title is the schema name."""
        schema = cls.model_json_schema()
        schema["title"] = cls.SCHEMA
        schema["$comment"] = f"FrankenBot {cls.schema_id()}"
        return schema

    def to_bytes(self) -> bytes:
        return self.model_dump_json().encode()


def message_types() -> dict[str, type[Message]]:
    """Every registered message model by schema name."""
    return dict(_REGISTRY)


def message_type(schema_id: str) -> type[Message] | None:
    """The model for a 'name/version' schema id, or None when it is unknown."""
    name, _, version = schema_id.partition("/")
    cls = _REGISTRY.get(name)
    if cls is None or (version and version != str(cls.VERSION)):
        return None
    return cls
