"""The router's own access control holds the brain's user off the answer key, fb/sim/**, whatever its session does.

Raw Zenoh sessions, no FrankenBot bus (whose own check would refuse first): each logs in as a role's user
(shared.bus.access). The truth is published, served and declared by ANOTHER session than the brain's: a session
hands its own puts to its own subscribers without the router, so a brain that published truth itself would see
it whatever the router does.

No test waits out a silence. Where nothing may arrive, something that does arrive comes after it: the same
session publishes (or declares) a marker on a key that flows, after the forbidden ones, and the test waits for
the marker. A session's samples reach a subscriber in the order it put them (one priority, reliable: the
observer, which may see the truth, gets every truth sample before the marker, and the test checks that it does),
and the router takes a session's declarations in order; so once the marker is in, whatever was forbidden would
have come before it. And each brain subscription that might get nothing is declared before one that must get
the marker, so it is known to be live.

Wildcards are tried both ways: a brain's session may put, delete, declare a token and ask on key expressions such
as `fb/s$*/x` or `fb/**`, which a rule on fb/sim/** alone does not stop (shared.bus.access says why).
"""

from __future__ import annotations

import contextlib
import stat
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from services.cluster import router
from shared.bus import Role, ZenohBus
from shared.bus.access import CREDENTIALS_FILE, Login, login_of, read_credentials
from shared.bus.zenoh_bus import default_credentials, zenoh_config
from shared.errors import BusError, ConfigError
from tests.sessions import raw_session

pytestmark = pytest.mark.bus

SIM = zenoh.KeyExpr("fb/sim/**")
WAIT_S = 10.0
N = 10  # truth samples


def is_sim(key: str) -> bool:
    return bool(zenoh.KeyExpr(key).intersects(SIM))


class Inbox:
    """What a subscriber (or a liveliness subscriber) got, in order."""

    def __init__(self) -> None:
        self.keys: list[str] = []
        self._cond = threading.Condition()

    def __call__(self, sample: Any) -> None:  # on a Zenoh thread
        with self._cond:
            self.keys.append(str(sample.key_expr))
            self._cond.notify_all()

    def wait_for(self, key: str, timeout: float = WAIT_S) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: key in self.keys, timeout)

    def sim_keys(self) -> list[str]:
        with self._cond:
            return [k for k in self.keys if is_sim(k)]


def until_live(send: Callable[[], None], key: str, inboxes: list[Inbox]) -> None:
    """Send `key` again and again until every inbox has it: their subscriptions have reached the router."""
    deadline = time.monotonic() + WAIT_S
    while True:
        send()
        if all(inbox.wait_for(key, 0.2) for inbox in inboxes):
            return
        assert time.monotonic() < deadline, f"{key} did not reach every subscriber within {WAIT_S} s"


def ok_keys(session: Any, selector: str) -> list[str]:
    """The keys of the good replies to a get (it returns once the router says no more are coming)."""
    return [str(r.ok.key_expr) for r in session.get(selector, timeout=WAIT_S) if r.ok is not None]


def until_answered(session: Any, selector: str) -> list[str]:
    """Ask until some reply comes: the queryable has reached the router."""
    deadline = time.monotonic() + WAIT_S
    while not (got := ok_keys(session, selector)):
        assert time.monotonic() < deadline, f"no reply to {selector} within {WAIT_S} s"
        time.sleep(0.05)
    return got


@pytest.fixture
def ns() -> str:
    """A chunk of our own in every key, so that nothing else on the shared test router counts."""
    return f"acl-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def sessions(zenoh_router: str) -> Iterator[dict[Role, Any]]:
    made = {role: raw_session(zenoh_router, role) for role in Role}
    try:
        yield made
    finally:
        for s in made.values():
            s.close()


def test_a_brain_receives_nothing_under_fb_sim_whatever_it_subscribes_to(sessions: dict[Role, Any], ns: str) -> None:
    brain, sim, observer = sessions[Role.BRAIN], sessions[Role.SIMULATOR], sessions[Role.OBSERVER]
    inboxes = {k: Inbox() for k in ("fb/sim/**", "fb/s$*/**", "fb/**", "**", "fb/robot/**")}
    entities = [brain.declare_subscriber(k, inbox) for k, inbox in inboxes.items()]
    live = Inbox()  # declared after the others: once it has the marker, the router has them all
    entities.append(brain.declare_subscriber(f"fb/svc/{ns}/*", live))
    seen = Inbox()
    entities.append(observer.declare_subscriber("fb/**", seen))
    warm, end = f"fb/svc/{ns}/warm", f"fb/svc/{ns}/end"  # fb/svc matches fb/s$*/** and fb/**, not fb/sim/**
    until_live(lambda: sim.put(warm, b"warm"), warm, [live, seen, inboxes["fb/s$*/**"], inboxes["fb/**"]])

    truth = [f"fb/sim/{ns}/truth{i}" for i in range(N)]
    for key in truth:
        sim.put(key, b"the simulator's truth")
    sim.put(f"fb/robot/{ns}/state", b"what a real robot reports")
    sim.put(end, b"end")
    for inbox in (live, seen, inboxes["fb/s$*/**"], inboxes["fb/**"], inboxes["**"]):
        assert inbox.wait_for(end), inbox.keys

    assert set(truth) <= set(seen.keys), seen.keys  # the observer got the truth, before the marker
    assert seen.keys.index(end) > max(seen.keys.index(k) for k in truth), seen.keys
    assert {k: inbox.sim_keys() for k, inbox in inboxes.items()} == {k: [] for k in inboxes}
    assert f"fb/robot/{ns}/state" in inboxes["fb/robot/**"].keys and f"fb/robot/{ns}/state" in inboxes["fb/**"].keys
    for e in entities:
        e.undeclare()


def test_a_brains_query_reaches_no_simulator_queryable(zenoh_router: str, sessions: dict[Role, Any], ns: str) -> None:
    brain, sim, observer = sessions[Role.BRAIN], sessions[Role.SIMULATOR], sessions[Role.OBSERVER]
    asked: list[str] = []

    def answer(query: Any) -> None:
        asked.append(str(query.key_expr))
        query.reply(f"fb/sim/{ns}/answer", b"the truth")

    entities = [
        sim.declare_queryable(f"fb/sim/{ns}/**", answer),
        sim.declare_queryable(f"fb/robot/{ns}/q", lambda q: q.reply(f"fb/robot/{ns}/q", b"state")),
    ]
    assert until_answered(observer, f"fb/sim/{ns}/**") == [f"fb/sim/{ns}/answer"]
    other_sim = raw_session(zenoh_router, Role.SIMULATOR)
    try:
        assert ok_keys(other_sim, f"fb/sim/{ns}/**") == [f"fb/sim/{ns}/answer"]
    finally:
        other_sim.close()
    before = len(asked)

    for selector in ("fb/sim/**", f"fb/sim/{ns}/**", f"fb/sim/{ns}/truth", "fb/s$*/**", f"fb/*/{ns}/**", "fb/**"):
        assert list(brain.get(selector, timeout=WAIT_S)) == [], selector  # not even an error reply
    assert ok_keys(brain, f"fb/robot/{ns}/q") == [f"fb/robot/{ns}/q"]
    assert ok_keys(brain, "fb/robot/**") == [f"fb/robot/{ns}/q"]
    # A get returns once its last reply is in: a query the router had let through would have been answered first.
    # (With everything allowed but a deny on fb/sim/**, the wildcard ones reached it: shared.bus.access.)
    assert len(asked) == before, asked
    for e in entities:
        e.undeclare()


def test_what_a_brain_puts_or_deletes_under_fb_sim_reaches_no_one(sessions: dict[Role, Any], ns: str) -> None:
    brain, sim, observer = sessions[Role.BRAIN], sessions[Role.SIMULATOR], sessions[Role.OBSERVER]
    at_sim, at_observer = Inbox(), Inbox()
    entities = [sim.declare_subscriber("fb/**", at_sim), observer.declare_subscriber("fb/**", at_observer)]
    warm, end = f"fb/robot/{ns}/warm", f"fb/robot/{ns}/end"
    # Through declared publishers, as the bus puts: one that the router tells of no subscriber (it had not told the
    # brain's session of fb/** subscriptions) drops what it puts before it leaves the session.
    markers = {k: brain.declare_publisher(k) for k in (warm, end)}
    until_live(lambda: markers[warm].put(b"warm"), warm, [at_sim, at_observer])

    forged = b'{"success": true, "reason": "forged"}'
    brain.put(f"fb/sim/{ns}/verdict", forged)
    for key in (f"fb/s$*/{ns}/verdict", f"fb/*/{ns}/verdict", f"**/{ns}/verdict"):  # Zenoh puts on wildcards too
        brain.put(key, forged)
    brain.delete(f"fb/sim/{ns}/truth")
    brain.delete(f"fb/s$*/{ns}/truth")
    pub = brain.declare_publisher(f"fb/sim/{ns}/anomaly")
    pub.put(b"a forged label")
    markers[end].put(b"end")  # fb/robot/** flows from the brain
    assert at_sim.wait_for(end) and at_observer.wait_for(end)
    assert at_sim.sim_keys() == [] and at_observer.sim_keys() == []
    for p in (pub, *markers.values()):
        p.undeclare()
    for e in entities:
        e.undeclare()


def test_a_brains_queryable_under_fb_sim_is_asked_nothing(sessions: dict[Role, Any], ns: str) -> None:
    brain, sim, observer = sessions[Role.BRAIN], sessions[Role.SIMULATOR], sessions[Role.OBSERVER]
    asked: list[str] = []
    forged_for: list[str] = []

    def answer(query: Any) -> None:
        asked.append(str(query.key_expr))
        query.reply(str(query.key_expr), b"a brain's answer")

    def forge(query: Any) -> None:  # a reply on the answer key, to whatever it is asked that it may answer so
        forged_for.append(str(query.key_expr))
        for key in (f"fb/sim/{ns}/verdict", f"fb/s$*/{ns}/verdict"):
            with contextlib.suppress(zenoh.ZError):  # Zenoh's own refusal: not a key the query asked for
                query.reply(key, b"a forged verdict")

    entities = [brain.declare_queryable(f"fb/sim/{ns}/verdict", answer), brain.declare_queryable("fb/**", forge)]
    entities.append(brain.declare_queryable(f"fb/robot/{ns}/brain", answer))  # after them: its reply proves all there
    assert until_answered(observer, f"fb/robot/{ns}/brain") == [f"fb/robot/{ns}/brain"]
    assert ok_keys(observer, f"fb/sim/{ns}/verdict") == [] and ok_keys(sim, f"fb/sim/{ns}/**") == []
    assert [k for k in ok_keys(observer, "fb/**") if is_sim(k)] == []
    assert asked == [f"fb/robot/{ns}/brain"]
    # What reached the brain's session, it hands to each of its queryables that match: the observer's ask of its
    # robot key, alone (the router passed on neither fb/sim/... nor fb/**).
    assert set(forged_for) == {f"fb/robot/{ns}/brain"}, forged_for
    for e in entities:
        e.undeclare()


def test_no_liveliness_crosses_the_boundary_either_way(sessions: dict[Role, Any], ns: str) -> None:
    brain, sim, observer = sessions[Role.BRAIN], sessions[Role.SIMULATOR], sessions[Role.OBSERVER]
    at_brain, at_observer, live = Inbox(), Inbox(), Inbox()
    entities = [
        brain.liveliness().declare_subscriber("fb/**", at_brain, history=True),
        brain.liveliness().declare_subscriber(f"fb/svc/{ns}/*", live, history=True),  # after it
        observer.liveliness().declare_subscriber("fb/**", at_observer, history=True),
    ]
    warm = f"fb/svc/{ns}/observer"  # until the brain's liveliness subscriptions are at the router
    entities.append(observer.liveliness().declare_token(warm))
    assert live.wait_for(warm) and at_brain.wait_for(warm)

    entities += [sim.liveliness().declare_token(f"fb/sim/{ns}/sim"), sim.liveliness().declare_token(f"fb/svc/{ns}/sim")]
    forged = [f"fb/sim/{ns}/brain", f"fb/s$*/{ns}/brain"]
    entities += [brain.liveliness().declare_token(k) for k in forged]
    entities.append(brain.liveliness().declare_token(f"fb/svc/{ns}/brain"))
    assert at_brain.wait_for(f"fb/svc/{ns}/sim") and at_observer.wait_for(f"fb/svc/{ns}/brain")
    assert at_observer.wait_for(f"fb/sim/{ns}/sim")  # the simulator's token is there, for the others
    assert f"fb/sim/{ns}/sim" not in at_brain.keys and not set(forged) & set(at_observer.keys), at_observer.keys
    alive = [str(r.ok.key_expr) for r in observer.liveliness().get("fb/**", timeout=WAIT_S) if r.ok is not None]
    assert f"fb/sim/{ns}/sim" in alive and f"fb/svc/{ns}/brain" in alive and not set(forged) & set(alive), alive
    alive = [str(r.ok.key_expr) for r in brain.liveliness().get(f"fb/*/{ns}/*", timeout=WAIT_S) if r.ok is not None]
    assert f"fb/svc/{ns}/sim" in alive and f"fb/sim/{ns}/sim" not in alive  # its own fb/sim token it knows itself
    for e in reversed(entities):
        e.undeclare()


def test_a_session_with_a_wrong_password_or_none_is_refused(zenoh_router: str) -> None:
    right = login_of(Role.BRAIN, default_credentials())
    with pytest.raises(zenoh.ZError):
        raw_session(zenoh_router, Role.BRAIN, password="not-" + right.password)
    with pytest.raises(zenoh.ZError):
        raw_session(zenoh_router, Role.SIMULATOR, password=right.password)  # the brain's password, another user
    with pytest.raises(zenoh.ZError):
        zenoh.open(zenoh_config("client", [zenoh_router], login=Login("intruder", right.password)))
    with pytest.raises(zenoh.ZError):
        zenoh.open(zenoh_config("client", [zenoh_router]))  # no login at all
    raw_session(zenoh_router, Role.BRAIN).close()  # the right one opens


async def test_a_bus_with_another_routers_credentials_is_refused(zenoh_router: str, tmp_path: Path) -> None:
    other = tmp_path / CREDENTIALS_FILE
    other.write_text("".join(f"{role}:another-routers-password\n" for role in Role))
    with pytest.raises(BusError, match="refused the brain user's password from"):
        await ZenohBus.connect("planner", [zenoh_router], 0.5, credentials=other)
    with pytest.raises(BusError, match="the router writes it at its first start"):
        await ZenohBus.connect("planner", [zenoh_router], 0.5, credentials=tmp_path / "none")


def test_the_router_writes_the_credentials_once_into_the_data_folder(tmp_path: Path) -> None:
    data = tmp_path / "data"
    env = {"FB_DATA_DIR": str(data), "FB_ZENOH_CREDENTIALS": ""}  # as under `make up`: none named
    path = data / CREDENTIALS_FILE
    with router(env=env) as endpoint:
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
        users = read_credentials(path)
        assert sorted(users) == sorted(Role) and len(set(users.values())) == len(Role)
        written = path.read_text()
        copy = tmp_path / "another-machine"  # a machine that runs brain services alone needs the brain's line alone
        copy.write_text(f"brain:{users['brain']}\n")
        raw_session(endpoint, Role.BRAIN, copy).close()
        with pytest.raises(ConfigError, match="no password for simulator"):
            raw_session(endpoint, Role.SIMULATOR, copy)
    with router(env=env) as endpoint:  # started again: the same passwords
        assert path.read_text() == written
        for role in Role:
            raw_session(endpoint, role, path).close()
