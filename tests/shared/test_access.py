"""The bus's credentials and the router's access control config (shared.bus.access), without a router.

What the router does with them is tests/shared/test_router_acl.py's (marker bus).
"""

from __future__ import annotations

import inspect
import json
import stat
from pathlib import Path

import pytest
import zenoh

from shared.bus import Role, keys
from shared.bus.access import (
    CREDENTIALS_FILE,
    MESSAGES,
    Login,
    NoCredentials,
    access_control,
    brain_keys,
    credentials_file,
    login_of,
    read_credentials,
    router_credentials,
)
from shared.bus.seal import referee_key
from shared.bus.zenoh_bus import router_config, zenoh_config
from shared.errors import ConfigError
from shared.settings import Settings


def test_the_file_is_the_configured_one_or_the_data_folders(tmp_path: Path) -> None:
    assert credentials_file(None, tmp_path) == tmp_path / CREDENTIALS_FILE
    assert credentials_file(tmp_path / "copy", tmp_path / "data") == tmp_path / "copy"


def test_a_blank_setting_is_no_setting(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("FB_ZENOH_CREDENTIALS", "")
    assert Settings().zenoh_credentials is None
    monkeypatch.setenv("FB_ZENOH_CREDENTIALS", str(tmp_path / "copy"))
    assert Settings().zenoh_credentials == tmp_path / "copy"


def test_the_router_writes_a_password_per_role_once(tmp_path: Path) -> None:
    path = tmp_path / "data" / CREDENTIALS_FILE
    users = router_credentials(path)
    assert sorted(users) == sorted(Role)
    assert len(set(users.values())) == 3 and all(len(p) >= 32 for p in users.values())
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert router_credentials(path) == users  # started again: the same
    assert [p.name for p in path.parent.iterdir()] == [CREDENTIALS_FILE]  # no temporary file left
    assert router_credentials(tmp_path / "elsewhere") != users  # a new data folder: new passwords


def test_a_client_reads_its_roles_line(tmp_path: Path) -> None:
    path = tmp_path / "copy"
    with pytest.raises(NoCredentials, match="the router writes it at its first start"):
        login_of(Role.BRAIN, path)
    path.write_text("brain:  s3cret:with:colons \n\n")  # as Zenoh reads it: after the first colon, stripped
    assert login_of(Role.BRAIN, path) == Login("brain", "s3cret:with:colons")
    with pytest.raises(ConfigError, match="no password for simulator"):
        login_of(Role.SIMULATOR, path)
    assert "s3cret" not in repr(login_of(Role.BRAIN, path))


@pytest.mark.parametrize("text", ["# a comment\nbrain:x\n", "brain\n", "brain:\n", ":x\n"])
def test_a_line_zenoh_would_refuse_is_refused(tmp_path: Path, text: str) -> None:
    path = tmp_path / "bad"
    path.write_text(text)
    with pytest.raises(ConfigError, match="line 1: not a user:password line"):
        read_credentials(path)


def test_the_router_refuses_a_file_without_every_role(tmp_path: Path) -> None:
    path = tmp_path / "partial"
    path.write_text("brain:x\nobserver:y\n")
    with pytest.raises(ConfigError, match="no password for simulator"):
        router_credentials(path)


def test_the_seal_key_is_still_written_once(tmp_path: Path) -> None:
    key = referee_key(None, tmp_path)
    assert referee_key(None, tmp_path) == key and len(key) == 64
    assert stat.S_IMODE((tmp_path / "referee.key").stat().st_mode) == 0o600
    assert referee_key("x" * 16, tmp_path) == b"x" * 16


def test_zenoh_takes_the_configs(tmp_path: Path) -> None:
    path = tmp_path / CREDENTIALS_FILE
    router_credentials(path)
    conf = json.loads(router_config(["tcp/127.0.0.1:9"], path).get_json("access_control"))
    assert conf["enabled"] is True and conf["default_permission"] == "deny"
    assert json.loads(router_config(["tcp/127.0.0.1:9"], path).get_json("transport/auth/usrpwd/dictionary_file")) == (
        str(path.resolve())
    )
    client = zenoh_config("client", ["tcp/127.0.0.1:9"], 1.0, Login("brain", "pw"))
    assert json.loads(client.get_json("transport/auth/usrpwd/user")) == "brain"


def test_zenoh_refuses_a_message_it_does_not_filter() -> None:
    """The names in MESSAGES are every one zenoh 1.10 takes; it refuses any other (no declare_publisher)."""
    conf = access_control()
    conf["rules"][0]["messages"] = ["declare_publisher"]
    with pytest.raises(zenoh.ZError, match="unknown variant `declare_publisher`"):
        zenoh.Config().insert_json5("access_control", json.dumps(conf))
    assert len(MESSAGES) == 9


def test_the_brain_may_use_every_namespace_but_the_simulators() -> None:
    conf = access_control()
    rules = {r["id"]: r for r in conf["rules"]}
    policies = {tuple(p["subjects"]): p["rules"] for p in conf["policies"]}
    subjects = {s["id"]: s["usernames"] for s in conf["subjects"]}
    assert subjects == {"brain": ["brain"], "referee": ["simulator", "observer"]}
    assert policies == {
        ("brain",): ["brain-keys", "what-others-declare", "truth"],
        ("referee",): ["everything"],
    }
    assert rules["truth"]["permission"] == "deny" and rules["truth"]["key_exprs"] == [keys.SIM_ALL]
    assert rules["everything"]["key_exprs"] == ["**"]
    for rule in (rules["everything"], rules["brain-keys"], rules["truth"]):
        assert rule["messages"] == list(MESSAGES) and rule["flows"] == ["ingress", "egress"]
    # The others' subscriptions and queryables, whatever their keys, the router tells the brain's session of; it
    # declares none of its own but under its namespaces, and takes no sample, reply, query or token but there.
    assert rules["what-others-declare"] == {
        "id": "what-others-declare",
        "messages": ["declare_subscriber", "declare_queryable"],
        "flows": ["egress"],
        "permission": "allow",
        "key_exprs": ["**"],
    }
    assert keys.SIM_ALL not in brain_keys() and len(brain_keys()) == len(keys.NAMESPACES) - 1
    for key in brain_keys():
        assert not zenoh.KeyExpr(key).intersects(zenoh.KeyExpr(keys.SIM_ALL)), key


def test_every_key_is_under_a_namespace_the_router_knows() -> None:
    """A key built under a namespace not in keys.NAMESPACES would be refused to the brain by the router."""
    built = []
    for name, fn in inspect.getmembers(keys, inspect.isfunction):
        reads = ("chunk", "task_id_of", "service_name_from_token")  # they take a key or a chunk apart
        if fn.__module__ != keys.__name__ or name.startswith("_") or name in reads:
            continue
        signature = inspect.signature(fn)
        if signature.return_annotation != "str":
            continue  # a predicate, not a key
        built.append(fn(*["fb/task/t1/request" if p == "query_key" else "x1" for p in signature.parameters]))
    built += [keys.ALL_SERVICE_TOKENS, keys.ALL_HEARTBEATS, keys.rpc_log(keys.sim_setup("r1"))]
    assert len(built) >= 45, built
    for key in built:
        root, namespace, *_ = key.split("/")
        assert root == keys.ROOT and namespace in keys.NAMESPACES, key
    assert {k.split("/")[1] for k in built} == set(keys.NAMESPACES)  # and none is there for nothing
