"""The router's own guard of the truth boundary: a Zenoh user per role, and what the brain's user may do.

Each session logs in to the router (Zenoh's user/password authentication, `transport/auth/usrpwd`) as its role's
user: `brain`, `simulator` or `observer`; the router refuses a session without a login or with a wrong password.
Its access control lets the simulator's and the observers' users do anything on `**`, and the brain's only on the
namespaces the brain's keys are built under (`fb/robot/**`, `fb/task/**`, ...: keys.NAMESPACES), the simulator's
`fb/sim/**` denied outright, for every message Zenoh 1.10 filters (put, delete, subscription, query, reply,
queryable, liveliness token, liveliness subscription and liveliness query), into the router and out of it.
Anything else is denied, but for the others' subscriptions and queryables on any key outside fb/sim/**, which the
router tells the brain's session of (the recorder's fb/**, say): a publisher that knows of no subscriber drops
what it puts before it leaves the session.

So a brain's session gets nothing of the answer key whatever it subscribes to (`fb/**`, `fb/s$*/**`), its queries
there have no reply, and what it publishes there reaches no one: whatever the brain's code does with a raw Zenoh
session. The bus's own check (shared.bus.roles) refuses the same before anything is sent, and says why.

Why not everything allowed but fb/sim/** (checked with eclipse-zenoh 1.10): a rule applies to a message whose key
expression the rule's INCLUDES, not to one that merely intersects it. With `default_permission: "allow"` and a
deny on fb/sim/**, the brain's put on `fb/s$*/x` (or `fb/*/x`, or `**`) reached the simulator's subscriber to
fb/sim/**, its get on `fb/**` or `fb/s$*/**` reached the simulator's queryables (only their replies were stopped),
and its liveliness token on `fb/s$*/x` was seen there too. Only an allow-list can stop what a wildcard carries.

Several hosts (HUBS): each host has its router, and a robot host's joins the brain host's, the hub, logging in to
it as the observer's user, so the hub takes that link as the referee's side's. The joining router cannot tell who is
at the other end of the link it opened (a password proves the one who connects, not the one connected to), so it
takes the link from the hub by the hub's Zenoh id (FB_ZENOH_HUB_ID): an id is not a proof, but a process that could
claim it on that host could as well read the credentials file there. Each router holds its own clients to their
users' rules; what crosses between routers is what their clients may send.

One thing no router can stop: a session hands its own puts to its own matching subscribers without the router
(so a brain subscribed to fb/sim/** sees what it publishes there itself, and nobody else does).

The passwords are in one file, a `user:password` line per role: the router's user dictionary, and where a client
reads its role's password. It is FB_ZENOH_CREDENTIALS where set, otherwise `zenoh-credentials` in FB_DATA_DIR,
which the router writes (mode 0600, a random password per role) at its first start and reuses afterwards; the
services on the router's machine read it there (under `make up` and services.cluster they share FB_DATA_DIR).
Another machine is given a copy (FB_ZENOH_CREDENTIALS names it): a client needs its own role's line alone.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shared.bus.keys import NAMESPACES, ROOT, SIM_ALL
from shared.bus.roles import Role
from shared.bus.secretfile import write_once
from shared.errors import ConfigError

CREDENTIALS_FILE = "zenoh-credentials"
HUB_ID = "f7a4b1e5c0de4b1e5f7a4b1e5c0de4b1"  # the hub router's Zenoh id, unless FB_ZENOH_HUB_ID says another

# Every message zenoh 1.10's access control filters (its config refuses any other name: `declare_publisher`, say).
MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)


@dataclass(frozen=True)
class Login:
    """A session's user and password, as the router knows them."""

    user: str
    password: str = ""

    def __repr__(self) -> str:  # never the password in a log line or a test report
        return f"Login(user={self.user!r})"


class NoCredentials(ConfigError):
    """The credentials file is not there (yet: the router writes it at its first start)."""


def credentials_file(configured: Path | None, data_dir: Path) -> Path:
    """Where the credentials are: `configured` (FB_ZENOH_CREDENTIALS), or else `data_dir`/zenoh-credentials."""
    return configured if configured is not None else data_dir / CREDENTIALS_FILE


def new_credentials() -> str:
    """A credentials file's text: a line per role, each with a new random password."""
    return "".join(f"{role}:{secrets.token_hex(24)}\n" for role in Role)


def read_credentials(path: Path) -> dict[str, str]:
    """The file's users and their passwords; NoCredentials when it is not there, ConfigError when a line is not
    `user:password` (Zenoh's own reading: blank lines are skipped, the password is what follows the first colon,
    without surrounding blanks; it refuses a file with any other line, comments included)."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise NoCredentials(
            f"no Zenoh credentials file {path}: the router writes it at its first start (FB_DATA_DIR); another "
            "machine needs a copy of the router's, named by FB_ZENOH_CREDENTIALS"
        ) from None
    users: dict[str, str] = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        user, colon, password = line.partition(":")
        if not colon or not user.strip() or not password.strip():
            raise ConfigError(f"{path}, line {n}: not a user:password line")
        users[user.strip()] = password.strip()
    return users


def router_credentials(path: Path) -> dict[str, str]:
    """The router's user dictionary: the file's, written now (a new random password per role) when it is not there
    yet. ConfigError when it lacks a role's user: a session of that role could never log in."""
    write_once(path, new_credentials())
    users = read_credentials(path)
    missing = [str(role) for role in Role if role not in users]
    if missing:
        raise ConfigError(
            f"{path} has no password for {', '.join(missing)}: the router needs a user:password line for each role "
            f"({', '.join(Role)}); delete the file for a new one (and give every other machine the new copy)"
        )
    return users


def login_of(role: Role, path: Path) -> Login:
    """The login of `role`'s sessions, from the credentials file at `path` (NoCredentials: not there yet)."""
    users = read_credentials(path)
    if role not in users:
        raise ConfigError(f"{path} has no password for {role}: copy its {role}:... line from the router's file")
    return Login(str(role), users[role])


def brain_keys() -> list[str]:
    """The key expressions the brain's user may use: every namespace's but the simulator's."""
    return [k for k in (f"{ROOT}/{ns}/**" for ns in NAMESPACES) if k != SIM_ALL]


def access_control(hub: str | None = None) -> dict[str, Any]:
    """The router's `access_control` config: anything of the simulator's and the observers' users; of the brain's,
    what is under the brain's namespaces and not under fb/sim/**, and the others' declarations on any key but
    fb/sim/**'s; nothing else. `hub`: the Zenoh id of the router this one joins (a robot host's router joins the
    brain host's), whose link it takes as the referee's side (see HUBS above)."""
    every = {"messages": list(MESSAGES), "flows": ["ingress", "egress"]}
    subjects: list[dict[str, Any]] = [
        {"id": "referee", "usernames": [str(Role.SIMULATOR), str(Role.OBSERVER)]},
        {"id": "brain", "usernames": [str(Role.BRAIN)]},
    ]
    policies: list[dict[str, Any]] = [
        {"id": "the-referee-side", "rules": ["everything"], "subjects": ["referee"]},
        {"id": "the-truth-boundary", "rules": ["brain-keys", "what-others-declare", "truth"], "subjects": ["brain"]},
    ]
    if hub is not None:
        subjects.append({"id": "hub", "zids": [hub]})
        policies.append({"id": "the-hub", "rules": ["everything"], "subjects": ["hub"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {"id": "everything", **every, "permission": "allow", "key_exprs": ["**"]},
            {"id": "brain-keys", **every, "permission": "allow", "key_exprs": brain_keys()},
            {
                "id": "what-others-declare",
                "messages": ["declare_subscriber", "declare_queryable"],
                "flows": ["egress"],
                "permission": "allow",
                "key_exprs": ["**"],
            },
            {"id": "truth", **every, "permission": "deny", "key_exprs": [SIM_ALL]},
        ],
        "subjects": subjects,
        "policies": policies,
    }
