"""Runtime edits of the tree (MAH tier 2): insert after, insert before, replace; node ids already there never change."""

from __future__ import annotations

from collections.abc import Sequence

from shared.program.tree import SEQUENTIAL_KINDS, FunctionSpec, HetProgram, IfNode, Node


class HetEditError(ValueError):
    """An edit the tree cannot take (unknown anchor, a structural node, a duplicate id)."""


def fresh_ids(program: HetProgram, n: int, prefix: str = "e") -> list[str]:
    """`n` node ids not yet in the table: e1, e2, ..."""
    out: list[str] = []
    k = 1
    while len(out) < n:
        candidate = f"{prefix}{k}"
        if candidate not in program.nodes:
            out.append(candidate)
        k += 1
    return out


def _chain(program: HetProgram, new: Sequence[Node], then: str | None) -> list[Node]:
    if not new:
        raise HetEditError("nothing to insert")
    for n in new:
        if n.kind not in SEQUENTIAL_KINDS:
            raise HetEditError(f"only sequential nodes can be inserted, not {n.kind}")
        if n.id in program.nodes:
            raise HetEditError(f"node id {n.id!r} is already in the tree")
    if len({n.id for n in new}) != len(new):
        raise HetEditError("inserted node ids repeat")
    ids = [n.id for n in new[1:]] + [then]
    return [n.model_copy(update={"next": nxt}) for n, nxt in zip(new, ids, strict=True)]


def _redirect(program: HetProgram, old: str, new: str) -> tuple[dict[str, Node], dict[str, FunctionSpec], dict]:
    """Structural links (next, then, orelse, entries) that point at `old` now point at `new`; jumps keep theirs."""
    nodes: dict[str, Node] = {}
    for nid, n in program.nodes.items():
        update: dict[str, str] = {}
        if n.next == old:
            update["next"] = new
        if isinstance(n, IfNode):
            if n.then == old:
                update["then"] = new
            if n.orelse == old:
                update["orelse"] = new
        nodes[nid] = n.model_copy(update=update) if update else n
    functions = {
        k: (f.model_copy(update={"entry": new}) if f.entry == old else f) for k, f in program.functions.items()
    }
    handlers = {k: (h.model_copy(update={"entry": new}) if h.entry == old else h) for k, h in program.handlers.items()}
    return nodes, functions, handlers


def insert_after(program: HetProgram, anchor: str, new: Sequence[Node]) -> HetProgram:
    """Run `new` (in order) right after the sequential node `anchor`."""
    node = program.nodes.get(anchor)
    if node is None:
        raise HetEditError(f"no node {anchor!r}")
    if node.kind not in SEQUENTIAL_KINDS or node.kind in ("exit", "escalate"):
        raise HetEditError(f"cannot insert after a {node.kind} node")
    chain = _chain(program, new, node.next)
    nodes = dict(program.nodes)
    nodes[anchor] = node.model_copy(update={"next": chain[0].id})
    nodes.update({n.id: n for n in chain})
    return program.model_copy(update={"nodes": nodes})


def insert_before(program: HetProgram, anchor: str, new: Sequence[Node]) -> HetProgram:
    """Run `new` right before `anchor`: every structural link to `anchor` now leads to the first new node."""
    if anchor not in program.nodes:
        raise HetEditError(f"no node {anchor!r}")
    chain = _chain(program, new, anchor)
    nodes, functions, handlers = _redirect(program, anchor, chain[0].id)
    nodes.update({n.id: n for n in chain})
    return program.model_copy(update={"nodes": nodes, "functions": functions, "handlers": handlers})


def replace_node(program: HetProgram, target: str, new: Sequence[Node]) -> HetProgram:
    """Replace the skill/call node `target` with the sequence `new` (e.g. one grasp by locate, move, grasp)."""
    node = program.nodes.get(target)
    if node is None:
        raise HetEditError(f"no node {target!r}")
    if node.kind not in ("skill", "call"):
        raise HetEditError(f"only skill and call nodes can be replaced, not {node.kind}")
    chain = _chain(program, new, node.next)
    nodes, functions, handlers = _redirect(program, target, chain[0].id)
    del nodes[target]
    nodes.update({n.id: n for n in chain})
    return program.model_copy(update={"nodes": nodes, "functions": functions, "handlers": handlers})
