"""Every key function in shared.bus.keys yields a valid Zenoh key expression; ids that would break a key are refused."""

from __future__ import annotations

import inspect
from collections.abc import Callable

import pytest
import zenoh

from shared.bus import keys

# Functions that read a key instead of building one (their parameter is named `key`).
PARSERS = {"service_name_from_token", "task_id_of", "is_log_key", "key_matches", "key_intersects", "is_sim_key"}
SAMPLE_CHUNK = "ur5e-1.a_B"
SAMPLE_KEY = "fb/robot/ur5e-1/observe"
BAD_CHUNKS = ["a/b", "*", "**", "", "$", "a$b", "a b", " ", "a\n", "a?b", "a#b", "é", "a*"]
# ANY, ANY_TASK, ...: an id that some key functions accept to build a subscription's key expression.
ANY_IDS = {v for n, v in vars(keys).items() if n.startswith("ANY") and isinstance(v, str)}


def _public_functions() -> dict[str, Callable[..., object]]:
    return {
        name: fn
        for name, fn in inspect.getmembers(keys, inspect.isfunction)
        if fn.__module__ == keys.__name__ and not name.startswith("_")
    }


BUILDERS = {n: f for n, f in _public_functions().items() if n not in PARSERS and n != "chunk"}


def _sample_args(fn: Callable[..., object]) -> list[str]:
    return [SAMPLE_KEY if p.endswith("key") else SAMPLE_CHUNK for p in inspect.signature(fn).parameters]


def _assert_valid_key(key: object) -> None:
    assert isinstance(key, str)
    zenoh.KeyExpr(key)  # raises on an invalid key expression
    assert key.startswith(keys.ROOT + "/")
    assert "*" not in key and "$" not in key and "?" not in key and "#" not in key
    assert "" not in key.split("/")


def test_there_are_builders_and_every_public_function_is_classified() -> None:
    assert len(BUILDERS) >= 20
    for name in PARSERS:
        assert name in _public_functions(), f"{name} is listed as a parser but does not exist"


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_builder_yields_a_valid_key(name: str) -> None:
    fn = BUILDERS[name]
    _assert_valid_key(fn(*_sample_args(fn)))


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_builder_refuses_bad_ids(name: str) -> None:
    fn = BUILDERS[name]
    params = list(inspect.signature(fn).parameters)
    for i, param in enumerate(params):
        for bad in BAD_CHUNKS if not param.endswith("key") else ["robot/x", "", "x/fb/y"]:
            if bad in ANY_IDS and _accepts_any(fn, i):
                continue  # on purpose, to subscribe to every robot or task: see test_any_id_matches_every_id
            args = _sample_args(fn)
            args[i] = bad
            with pytest.raises(ValueError):
                fn(*args)


def _accepts_any(fn: Callable[..., object], position: int) -> bool:
    args = _sample_args(fn)
    args[position] = keys.ANY
    try:
        fn(*args)
    except ValueError:
        return False
    return True


ANY_CAPABLE = [
    (name, i) for name, fn in sorted(BUILDERS.items()) for i in range(len(_sample_args(fn))) if _accepts_any(fn, i)
]


def test_any_is_accepted_where_services_subscribe_to_every_id() -> None:
    assert {"*"} == ANY_IDS
    capable = {name for name, _ in ANY_CAPABLE}
    assert {"task_event", "task_result", "task_program", "task_plan_request", "robot_info"} <= capable
    assert not capable & {"service_token", "heartbeat", "log", "rpc_log"}


@pytest.mark.parametrize(("name", "position"), ANY_CAPABLE)
def test_any_id_matches_every_id(name: str, position: int) -> None:
    fn = BUILDERS[name]
    args = _sample_args(fn)
    args[position] = keys.ANY
    pattern = zenoh.KeyExpr(fn(*args))
    for concrete in ("t-1", "ur5e-2"):
        args[position] = concrete
        assert pattern.includes(zenoh.KeyExpr(fn(*args)))
    args[position] = "**"
    with pytest.raises(ValueError):
        fn(*args)


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_builders_give_distinct_keys(name: str) -> None:
    fn = BUILDERS[name]
    key = fn(*_sample_args(fn))
    others = {n: f(*_sample_args(f)) for n, f in BUILDERS.items() if n != name}
    assert key not in others.values()


def test_constants_are_valid_key_expressions() -> None:
    constants = {n: v for n, v in vars(keys).items() if n.isupper() and isinstance(v, str)}
    assert {"ROOT", "ALL", "ALL_SERVICE_TOKENS", "ANY_TASK"} <= set(constants)
    for name, value in constants.items():
        zenoh.KeyExpr(value)
        if "ALL" not in name and not name.startswith("ANY"):
            assert "*" not in value, name


def test_wildcard_constants_match_what_they_promise() -> None:
    everything = zenoh.KeyExpr(keys.ALL)
    for fn in BUILDERS.values():
        assert everything.includes(zenoh.KeyExpr(fn(*_sample_args(fn))))
    tokens = zenoh.KeyExpr(keys.ALL_SERVICE_TOKENS)
    assert tokens.includes(zenoh.KeyExpr(keys.service_token("planner", "123")))
    assert not tokens.includes(zenoh.KeyExpr(keys.heartbeat("planner", "123")))


TASK_BUILDERS = sorted(n for n, f in BUILDERS.items() if list(inspect.signature(f).parameters) == ["task"])


def test_task_builders_found() -> None:
    assert {"task_event", "task_result", "vlm_request"} <= set(TASK_BUILDERS)


@pytest.mark.parametrize("good", ["a", "ur5e-1", "A_b.c-9", "0", "..", "x" * 200])
def test_chunk_accepts_ids(good: str) -> None:
    assert keys.chunk(good) == good


@pytest.mark.parametrize("bad", [*BAD_CHUNKS, None, 3])
def test_chunk_rejects(bad: object) -> None:
    with pytest.raises(ValueError):
        keys.chunk(bad)  # type: ignore[arg-type]


def test_service_name_from_token_round_trips() -> None:
    assert keys.service_name_from_token(keys.service_token("robot-sim", "42")) == "robot-sim"
    for bad in ["fb/svc/a", "fb/svc/a/b/c", "x/svc/a/b", "fb/heartbeat/a/b", ""]:
        with pytest.raises(ValueError):
            keys.service_name_from_token(bad)


@pytest.mark.parametrize("name", TASK_BUILDERS)
def test_task_id_of_round_trips(name: str) -> None:
    assert keys.task_id_of(BUILDERS[name]("t-42")) == "t-42"


def test_task_id_of_rejects_other_keys() -> None:
    for bad in [keys.robot_state("r"), "fb/task", "task/x/event", ""]:
        with pytest.raises(ValueError):
            keys.task_id_of(bad)


@pytest.mark.parametrize(
    "query_key", [keys.memory_context(), keys.memory_reuse(), keys.expert_diagnose(), keys.perception_observe("r-1")]
)
def test_rpc_log_round_trips(query_key: str) -> None:
    logged = keys.rpc_log(query_key)
    _assert_valid_key(logged)
    assert logged != query_key
    prefix = keys.rpc_log(keys.ROOT + "/x")[: -len("x")]
    assert logged.startswith(prefix)
    assert keys.ROOT + "/" + logged[len(prefix) :] == query_key


def test_is_log_key() -> None:
    assert keys.is_log_key(keys.log("planner", "1"))
    assert not keys.is_log_key(keys.heartbeat("planner", "1"))
    assert not keys.is_log_key(keys.rpc_log(keys.memory_context()))
