"""Instructions read as signatures: which of the ten tasks an instruction asks for, and the scene object in each
of its roles.

The reading is deterministic and conservative. The words are normalized (case, punctuation, politeness, articles,
contractions), then the whole instruction must fit one phrasing of one task, with no word left over, and each
object word must name one object of the scene now, and no other. Everything else is refused with its reason: a
missed reading costs one VLM call, a wrong one runs the program of another task (the inverse of a stack, another
container), the one error a reused program must never make. So negations, two steps in one instruction, counts
that are not the task's, words the scene could also read as another of its objects, and any word not in a
phrasing are refused, never guessed past.

The offline planner reads instructions here, and so is memory's reuse to: then every phrasing one understands,
the other understands too.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

from shared import tasks
from shared.errors import IntentError

Roles = tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class Signature:
    """What an instruction asks for: the task's intent and, in the intent's fixed role order, the object in each
    role (`stack` with (("top", "red_block"), ("base", "blue_block"))). Equal signatures ask for the same task."""

    intent: str
    roles: Roles

    @property
    def key(self) -> str:
        """The signature as one canonical string: stack(top=red_block, base=blue_block)."""
        return f"{self.intent}({', '.join(f'{role}={name}' for role, name in self.roles)})"

    @property
    def shape(self) -> str:
        """The intent and its role names only, stack(top, base): what a program with object slots can match."""
        return f"{self.intent}({', '.join(role for role, _ in self.roles)})"

    @property
    def objects(self) -> tuple[str, ...]:
        """The objects in role order."""
        return tuple(name for _, name in self.roles)

    def role(self, name: str) -> str:
        """The object in role `name`; KeyError if the intent has no such role."""
        for role, obj in self.roles:
            if role == name:
                return obj
        raise KeyError(f"{self.key} has no role {name!r}")

    def __str__(self) -> str:
        return self.key


# Each intent and the task (as shared.tasks and the scenes name it) it is.
TASKS = {
    "pick": "block_picking",
    "stack": "block_stacking",
    "close_drawer": "drawer_closing",
    "press_button": "button_pressing",
    "store": "toy_storing",
    "pack": "shoes_packing",
    "sort_trash": "trash_sorting",
    "plug": "usb_plugging",
    "stand_upright": "pen_reorienting",
    "pour": "tea_pouring",
}


def read(instruction: str, objects: Sequence[str]) -> Signature:
    """The signature of `instruction` in a scene holding `objects`; IntentError when it is not surely one.

    The error says why: not understood (`understood` False: no known phrasing, or one that may mean something
    else), or understood and impossible here (an object missing, a block on itself). With no objects, names are
    not checked against a scene.
    """
    words = _normalize(instruction)
    _refuse_cues(instruction, words)
    text = "".join(" " + w for w in words)
    intents: set[str] = set()
    signatures: set[Signature] = set()
    errors: list[IntentError] = []
    for intent, pattern, build in _RULES:
        match = pattern.fullmatch(text)
        if match is None:
            continue
        intents.add(intent)
        try:
            signatures.add(build(match, objects))
        except IntentError as e:
            errors.append(e)
    if len(intents) > 1 or len(signatures) > 1 or (signatures and errors):
        raise _not_understood(instruction, "it reads as more than one task")
    if signatures:
        return signatures.pop()
    if errors:
        first = errors[0]
        raise first if first.understood else _not_understood(instruction, first.why)
    raise _not_understood(instruction, _why(words))


def signature(instruction: str, objects: Sequence[str]) -> Signature | None:
    """The signature of `instruction` in a scene holding `objects`, or None where `read` refuses it."""
    try:
        return read(instruction, objects)
    except IntentError:
        return None


# ---------------------------------------------------------------- words
_CONTRACTIONS = (
    (r"\bwon'?t\b", "will not"),
    (r"\bcan'?t\b", "can not"),
    (r"\bcannot\b", "can not"),
    (r"\bshan'?t\b", "shall not"),
    (r"n't\b", " not"),
    (r"\bi'd\b", "i would"),
    (r"\blet's\b", "let us"),
    (r"'s\b", ""),
)
_DROPPED = {"the", "a", "an", "please", "kindly", "its", "my", "your"}
_LEAD = (
    ("i", "would", "like", "you", "to"),
    ("i", "want", "you", "to"),
    ("i", "need", "you", "to"),
    ("go", "ahead", "and"),
    ("can", "you"),
    ("could", "you"),
    ("would", "you"),
    ("will", "you"),
    ("now",),
    ("just",),
)
_TRAIL = (("thank", "you"), ("thanks",), ("for", "me"), ("now",))


def _normalize(instruction: str) -> list[str]:
    """The instruction's words: lower case, contractions expanded, no punctuation, articles or politeness."""
    text = instruction.lower().replace("\u2019", "'")
    for pattern, replacement in _CONTRACTIONS:
        text = re.sub(pattern, replacement, text)
    words = [w for w in re.findall(r"[a-z0-9]+", text) if w not in _DROPPED]
    stripped = True
    while stripped:
        stripped = False
        for lead in _LEAD:
            if tuple(words[: len(lead)]) == lead:
                words, stripped = words[len(lead) :], True
        for trail in _TRAIL:
            if len(words) > len(trail) and tuple(words[-len(trail) :]) == trail:
                words, stripped = words[: -len(trail)], True
    return words


_NEGATION = {"not", "never", "no", "without", "nor", "neither", "except", "unless", "nothing", "avoid", "stop"}
_NEGATION |= {"dont", "doesnt", "didnt", "isnt", "arent", "wont", "cant", "shouldnt", "mustnt"}
_STEPS = {"then", "after", "afterwards", "before", "while", "once", "when", "whenever", "until", "till", "if"}
_STEPS |= {"finally", "also", "later", "meanwhile", "again", "twice", "thrice", "times"}


def _refuse_cues(instruction: str, words: list[str]) -> None:
    """Refuses what no phrasing may hold whatever the rest: a negation, or steps and conditions beside the task."""
    for w in words:
        if w in _NEGATION:
            raise _not_understood(instruction, f"{w!r}: a negation, which only a VLM reads")
        if w in _STEPS:
            raise _not_understood(instruction, f"{w!r}: more than one step, or a condition")


_OTHER_TASKS = {"unstack", "off", "out", "open", "remove", "empty", "unplug", "pull", "undo", "disconnect", "eject"}
_OTHER_TASKS |= {"lay", "under", "beneath", "below", "underneath", "next", "beside", "behind", "unpack", "spill"}
_COUNTS = {"all", "every", "each", "both", "any", "some", "several", "many", "two", "three", "four", "five"}
_COUNTS |= {"blocks", "cubes", "bricks", "pens", "toys", "cups", "buttons", "drawers", "shoe", "ones"}
_REFERENCES = {"it", "them", "that", "this", "these", "those", "one", "other", "another", "same", "which"}
_REFERENCES |= {"something", "anything", "everything", "first", "second", "third", "last", "left", "right"}
_BOTH = {"and", "or", "plus", "either", "as"}


def _why(words: list[str]) -> str:
    """The likeliest reason no phrasing fits, from the words that most often make it so."""
    for cues, why in (
        (_OTHER_TASKS, "{!r} asks for another task than the ones known"),
        (_COUNTS, "{!r}: not the number of objects of a known task"),
        (_REFERENCES, "{!r}: which object is meant is not sure"),
        (_BOTH, "{!r}: more than one task or object"),
    ):
        hit = next((w for w in words if w in cues), None)
        if hit is not None:
            return why.format(hit)
    return ""


def _not_understood(instruction: str, why: str) -> IntentError:
    return IntentError(f"not understood: {instruction!r}" + (f" ({why})" if why else ""), understood=False, why=why)


def _any(*phrases: str) -> str:
    """A regex for one of the phrases, each word preceded by a space (as the normalized text has them)."""
    return "(?:" + "|".join(" " + p for p in sorted(phrases, key=len, reverse=True)) + ")"


def _opt(part: str) -> str:
    return f"(?:{part})?"


def _group(name: str, part: str) -> str:
    return f"(?P<{name}>{part})"


# What a block's colour may not be: words that say which block by other means, or that belong to the phrasing.
_NOT_COLOURS = {"up", "down", "in", "on", "off", "out", "into", "onto", "over", "of", "to", "top", "bottom", "me"}
_NOT_COLOURS |= {"block", "cube", "brick", "big", "small", "large", "little", "tall", "short", "middle", "near"}
_NOT_COLOURS |= {"nearest", "closest", "far", "farthest", "biggest", "smallest", "what", "whichever", "none"}
_NOT_COLOURS |= {"either", "neither", "no", "you", "their", "and", "or", "six", "seven", "eight", "nine", "ten"}
_NOT_COLOURS |= _REFERENCES | _COUNTS
# A colour with no noun after it ("stack the red on the blue") must be one of these: "on the table" is no block.
_COLOURS = ("red", "green", "blue", "yellow", "orange", "purple", "pink", "white", "black", "grey", "gray", "brown")


def _colour(name: str) -> str:
    """A block's colour before its noun: one word, none of those that name a block by other means (one, top)."""
    return f" (?P<{name}>(?!(?:{'|'.join(sorted(_NOT_COLOURS))})\\b)[a-z]+)"


def _bare_colour(name: str) -> str:
    """A block's colour with no noun after it: a colour word."""
    return f" (?P<{name}>{'|'.join(_COLOURS)})"


# ---------------------------------------------------------------- objects
def _need(objects: Sequence[str], *names: str) -> None:
    """Understood, and impossible here: some of the names are not in the scene (not checked with no scene)."""
    missing = [n for n in dict.fromkeys(names) if objects and n not in objects]
    if missing:
        raise IntentError(
            f"there is no {', '.join(missing)} in the scene (objects: {', '.join(objects) or 'none'})", understood=True
        )


def _blocks(objects: Sequence[str], *colours: str) -> list[str]:
    """The scene's block of each colour (red_block, or red_cube or red_brick where the scene names it so); not
    understood where the scene has two (red_block and red_block_2)."""
    names = []
    for colour in colours:
        kinds = {f"{colour}_{noun}" for noun in ("block", "cube", "brick")}
        named = [o for o in objects if "_".join(w for w in o.split("_") if not w.isdigit()) in kinds]
        if len(named) > 1:
            raise _unsure(f"{' and '.join(named)} are both {colour} blocks")
        names.append(named[0] if named else f"{colour}_block")
    _need(objects, *names)
    return names


def _unsure(why: str) -> IntentError:
    """Not understood, for a reason `read` gives with the instruction."""
    return IntentError(why, understood=False, why=why)


@dataclass(frozen=True)
class _Noun:
    """The words for one object of a task: phrases that name only it, unless the scene has another object of that
    name (a cup where there is a red_cup too), and words that may name other objects too: a cup is the pen holder
    only where the scene has no cup. A modifier before either ("the other cup") makes it the second kind."""

    target: str
    specific: tuple[str, ...]
    generic: tuple[str, ...] = ()
    modifiers: tuple[str, ...] = ()

    def rx(self, group: str, generic: bool = True) -> str:
        nouns = _any(*self.specific, *(self.generic if generic else ()))
        return _group(group, (_opt(_any(*self.modifiers)) if self.modifiers else "") + nouns)

    def resolve(self, match: re.Match[str], group: str, objects: Sequence[str]) -> str:
        """The target (also where the instruction leaves it unsaid), unless the words used, or none, may name another
        object of the scene."""
        phrase = (match.groupdict().get(group) or "").strip()
        others = [o for o in objects if o != self.target]
        if not phrase:  # unsaid: another of its kind ("pour the tea" with two cups)
            others = [o for o in others if _noun(o) == _noun(self.target)]
            if others:
                raise _unsure(f"the {self.target} goes unsaid, and the scene has {', '.join(others)} too")
            return self.target
        word = phrase.split()[-1]
        kin = {word, _noun(self.target)}
        if phrase not in self.specific:  # the word in any name (a box may be the shoebox), or another of its kind
            others = [o for o in others if word in o or _noun(o) in kin]
        elif " " not in phrase:  # another of its kind: the cup may be the red_cup
            others = [o for o in others if _noun(o) in kin]
        else:  # the phrase as another name: the toy box may be a toy_box
            others = [o for o in others if phrase.replace(" ", "") == o.replace("_", "")]
        if others:
            raise _unsure(f"{phrase!r} may name the {', '.join(dict.fromkeys(others))} rather than the {self.target}")
        return self.target


def _noun(name: str) -> str:
    """The noun of an object's name: its last word that is not a number (cup for red_cup, drawer for drawer_2)."""
    words = [w for w in name.split("_") if not w.isdigit()]
    return words[-1] if words else name


def _qualified(qualifiers: Iterable[str], words: Iterable[str]) -> tuple[str, ...]:
    """Each word after each qualifier, apart and joined: storage box, shoe box, shoebox."""
    return tuple(f"{q}{sep}{w}" for q in qualifiers for w in words for sep in (" ", ""))


_BOX_WORDS = ("box", "bin", "container", "crate", "case", "chest", "basket")
_HOLDER_WORDS = ("holder", "cup", "pot", "jar", "tidy")
_USB_WORDS = ("plug", "cable", "cord", "connector", "stick", "drive", "key")
_DRAWER = _Noun("drawer", ("drawer", "cabinet drawer"))
_TOY = _Noun("toy", ("toy",))
_BUTTON = _Noun("button", ("button",), ("switch",))
_STORAGE_BOX = _Noun("storage_box", _qualified(("storage", "toy"), _BOX_WORDS), _BOX_WORDS)
_SHOEBOX = _Noun("shoebox", (*_qualified(("shoe",), _BOX_WORDS), "their box"), _BOX_WORDS)
_PEN = _Noun("pen", ("pen",), ("pencil", "marker", "biro"))
_PEN_HOLDER = _Noun("pen_holder", _qualified(("pen", "pencil"), _HOLDER_WORDS), _HOLDER_WORDS)
_USB_PLUG = _Noun("usb_plug", ("usb", *(f"usb {w}" for w in _USB_WORDS)), ("plug", "cable", "connector"))
_USB_PORT = _Noun("usb_port", tuple(f"usb {w}" for w in ("port", "socket", "slot")), ("port", "socket", "slot"))
_TEAPOT = _Noun("teapot", ("teapot", "tea pot"), ("pot", "kettle", "jug", "pitcher"))
_CUP = _Noun("cup", ("cup", "teacup", "tea cup"), ("mug", "glass"), ("target", "other", "empty", "blue", "second"))


# ---------------------------------------------------------------- phrasings
Build = Callable[[re.Match[str], Sequence[str]], Signature]
_RULES: list[tuple[str, re.Pattern[str], Build]] = []


def _rule(intent: str, *patterns: str) -> Callable[[Build], Build]:
    """Registers `build` as what each pattern (a whole normalized instruction) means for `intent`."""

    def register(build: Build) -> Build:
        _RULES.extend((intent, re.compile(p), build) for p in patterns)
        return build

    return register


_BLOCK = _any("block", "cube", "brick")
_ON = _any("on", "onto", "on to", "on top of", "upon", "atop", "over")
_IN = _any("in", "into", "in to", "inside", "inside of")
_PICK = _any("pick up", "pick", "lift up", "lift", "grab", "grasp", "take", "raise", "hold")
_STACK = _any("stack", "put", "place", "set", "move")


@_rule("pick", _PICK + _opt(" up") + _colour("colour") + _BLOCK + _opt(" up"))
def _pick(m: re.Match[str], objects: Sequence[str]) -> Signature:
    [block] = _blocks(objects, m["colour"])
    return Signature("pick", (("object", block),))


@_rule(
    "stack",
    # "... on the blue block", "... onto the blue one", "... on the blue"
    _STACK + _colour("top") + _BLOCK + _ON + (_colour("base") + _any("block", "cube", "brick", "one")),
    _STACK + _colour("top") + _BLOCK + _ON + _bare_colour("base"),
    # "stack the red on the blue": the verb says they are blocks
    " stack" + _bare_colour("top") + _ON + _bare_colour("base") + _opt(_BLOCK),
)
def _stack(m: re.Match[str], objects: Sequence[str]) -> Signature:
    top, base = _blocks(objects, m["top"], m["base"])
    if top == base:
        raise IntentError(f"cannot stack {top} on itself", understood=True)
    return Signature("stack", (("top", top), ("base", base)))


@_rule(
    "close_drawer",
    _any("close", "shut") + _opt(_any("open", "opened")) + _DRAWER.rx("drawer") + _opt(_any("fully", "completely")),
    _any("push", "slide", "shove") + _DRAWER.rx("drawer") + _any("closed", "shut", "in"),
    _any("push", "slide", "shove") + " in" + _DRAWER.rx("drawer"),
)
def _close_drawer(m: re.Match[str], objects: Sequence[str]) -> Signature:
    return _fixed("close_drawer", objects, ("drawer", _DRAWER.resolve(m, "drawer", objects)))


@_rule(
    "press_button",
    _any("press", "push", "hit", "click", "activate", "tap", "press down", "push down", "depress")
    + _opt(" red")  # the button's colour
    + _BUTTON.rx("button")
    + _opt(" down"),
)
def _press_button(m: re.Match[str], objects: Sequence[str]) -> Signature:
    return _fixed("press_button", objects, ("button", _BUTTON.resolve(m, "button", objects)))


_AWAY = _opt(_any("away", "back"))


@_rule(
    "store",
    _any("put", "place", "store", "drop", "move", "stow")
    + _AWAY
    + _TOY.rx("toy")
    + _AWAY
    + _IN
    + _STORAGE_BOX.rx("box"),
    _any("store", "stow", "put away", "tidy up", "tidy away", "stow away") + _TOY.rx("toy"),
    _any("put", "place", "store", "stow", "tidy") + _TOY.rx("toy") + " away",
)
def _store(m: re.Match[str], objects: Sequence[str]) -> Signature:
    toy, box = _TOY.resolve(m, "toy", objects), _STORAGE_BOX.resolve(m, "box", objects)
    return _fixed("store", objects, ("object", toy), ("container", box))


_SHOES = _opt(_any("both", "two", "pair of", "both of")) + " shoes"


@_rule(
    "pack",
    _any("pack", "pack up") + _SHOES + _opt(" away"),
    _any("pack", "pack up", "put", "place", "move", "store") + _SHOES + _opt(" away") + _IN + _SHOEBOX.rx("box"),
)
def _pack(m: re.Match[str], objects: Sequence[str]) -> Signature:
    box = _SHOEBOX.resolve(m, "box", objects)
    return _fixed("pack", objects, ("left", "left_shoe"), ("right", "right_shoe"), ("container", box))


_TRASH = _any("trash", "garbage", "rubbish", "waste", "recycling", "litter")
_WHICH_BINS = _any("right", "correct", "proper", "appropriate", "respective", "matching", "their", "their own")
_WHICH_BINS += _opt(" respective")
_KIND = dict(cans="can", tins="can", bottles="bottle", paper="paper", papers="paper", cardboard="cardboard")
_BIN = {"recycling bin": "recycling_bin", "recycle bin": "recycling_bin", "paper bin": "paper_bin"}
_THROW = _any("put", "throw", "place", "move", "drop", "sort")


@_rule(
    "sort_trash",
    " sort" + _opt(" out") + _TRASH + _opt(" out") + _opt(_IN + _opt(_WHICH_BINS) + " bins"),
    # "put the rubbish in the right bins"; not "in the bins": that may be any bin
    _THROW + _opt(" away") + _TRASH + _IN + _WHICH_BINS + " bins",
)
def _sort_trash(m: re.Match[str], objects: Sequence[str]) -> Signature:
    return _trash(objects)


@_rule(
    "sort_trash",
    _THROW
    + _group("k1", _any(*_KIND))
    + _IN
    + _group("b1", _any(*_BIN))
    + " and"
    + _opt(_THROW)
    + _group("k2", _any(*_KIND))
    + _IN
    + _group("b2", _any(*_BIN)),
)
def _sort_kinds(m: re.Match[str], objects: Sequence[str]) -> Signature:
    """Each kind of trash named with its bin: the sorting of the scene's trash, where that is how it goes."""
    named = {_KIND[m["k1"].strip()]: _BIN[m["b1"].strip()], _KIND[m["k2"].strip()]: _BIN[m["b2"].strip()]}
    if len(named) < 2:
        raise _unsure("one kind of trash named twice")
    for kind, bin_ in named.items():
        if tasks.SORTING[kind] != bin_:
            raise _unsure(f"{kind} into the {bin_}, where the known sorting puts it in the {tasks.SORTING[kind]}")
    kinds = {o.split("_")[0] for o in tasks.trash_items(objects)}
    if kinds - set(named):
        raise _unsure(f"the scene also has {', '.join(sorted(kinds - set(named)))} to sort")
    if objects and set(named) - kinds:
        absent = ", ".join(sorted(set(named) - kinds))
        raise IntentError(f"there is no {absent} in the scene (objects: {', '.join(objects)})", understood=True)
    return _trash(objects)


def _trash(objects: Sequence[str]) -> Signature:
    """Every piece of trash of the scene, by kind and number (can1=can_1), then the bins they go in."""
    items = tasks.trash_items(objects)
    if objects and not items:
        raise IntentError(f"there is no trash to sort in the scene (objects: {', '.join(objects)})", understood=True)
    bins = sorted(set(items.values()) if objects else set(tasks.SORTING.values()))
    _need(objects, *bins)
    roles: list[tuple[str, str]] = []
    for kind in sorted({o.split("_")[0] for o in items}):
        of_kind = sorted((o for o in items if o.split("_")[0] == kind), key=_natural)
        roles += [(f"{kind}{i}", o) for i, o in enumerate(of_kind, 1)]
    return Signature("sort_trash", (*roles, *((b, b) for b in bins)))


def _natural(name: str) -> tuple[tuple[int, str], ...]:
    """can_2 before can_10."""
    return tuple((int(p), "") if p.isdigit() else (-1, p) for p in re.split(r"(\d+)", name))


_PLUG = _any("plug", "insert", "connect", "put", "push", "stick")
_TO = _any("in", "into", "in to", "to")


@_rule(
    "plug",
    # the USB named, the port may go unsaid; a bare "plug" or "cable" only with the port it goes in
    _PLUG + _opt(" in") + _USB_PLUG.rx("plug", generic=False) + _opt(" in") + _opt(_TO + _USB_PORT.rx("port")),
    _PLUG + _USB_PLUG.rx("plug") + _TO + _USB_PORT.rx("port"),
)
def _plug(m: re.Match[str], objects: Sequence[str]) -> Signature:
    plug, port = _USB_PLUG.resolve(m, "plug", objects), _USB_PORT.resolve(m, "port", objects)
    return _fixed("plug", objects, ("plug", plug), ("port", port))


_ON_END = _any("up", "upright", "on end", "vertical", "vertically")
_UPRIGHT = _any("back", "up", "upright", "vertically", "vertical", "on end", "standing", "standing up", "straight")


@_rule(
    "stand_upright",
    _any("put", "place", "set", "stand", "stick", "drop", "return", "move", "insert")
    + _PEN.rx("pen")
    + f"(?:{_UPRIGHT})*"
    + _IN
    + _PEN_HOLDER.rx("holder")
    + f"(?:{_UPRIGHT})*",
    _any("stand", "set", "turn", "flip", "put") + _PEN.rx("pen") + _ON_END,
    _any("reorient", "re orient", "upend", "right") + _PEN.rx("pen") + _opt(_IN + _PEN_HOLDER.rx("holder")),
)
def _stand_upright(m: re.Match[str], objects: Sequence[str]) -> Signature:
    pen, holder = _PEN.resolve(m, "pen", objects), _PEN_HOLDER.resolve(m, "holder", objects)
    return _fixed("stand_upright", objects, ("object", pen), ("holder", holder))


_TEA = _any("tea", "water", "contents", "liquid", "drink")
_CUP_WORDS = _CUP.rx("cup")


@_rule(
    "pour",
    " pour"
    + _opt(" out")
    + _opt(_any("some", "all", "all of"))
    + _TEA
    + _opt(" out")
    + _opt(_any("of", "from", "out of") + _TEAPOT.rx("pot"))
    + _opt(_any("in", "into", "in to", "to") + _CUP_WORDS),
    _any("pour", "empty", "tip") + _opt(" out") + _TEAPOT.rx("pot") + _opt(" out") + _opt(_IN + _CUP_WORDS),
    " fill" + _opt(" up") + _CUP_WORDS + _opt(" up") + _opt(" with" + _TEA + _opt(" from" + _TEAPOT.rx("pot"))),
    " pour" + _opt(" me") + _any("cup", "mug", "glass") + " of" + _any("tea", "water"),
)
def _pour(m: re.Match[str], objects: Sequence[str]) -> Signature:
    pot, cup = _TEAPOT.resolve(m, "pot", objects), _CUP.resolve(m, "cup", objects)
    return _fixed("pour", objects, ("vessel", pot), ("target", cup))


def _fixed(intent: str, objects: Sequence[str], *roles: tuple[str, str]) -> Signature:
    """A task whose objects the instruction cannot choose: its signature, once the scene holds them all."""
    _need(objects, *(name for _, name in roles))
    return Signature(intent, roles)
