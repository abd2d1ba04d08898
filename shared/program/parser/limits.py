"""The parser's limits: how large, deep and bounded a program may be, and the names it reserves."""

from __future__ import annotations

import re

MAX_PROGRAM_CHARS = 32_768
MAX_LINES = 1_000
MAX_STATEMENTS = 400  # every statement in every function
MAX_NODES = 1_000  # HET nodes after compilation
MAX_SYNTAX_DEPTH = 48  # nesting of the syntax tree, checked before anything recurses over it
MAX_BLOCK_DEPTH = 8  # if/for/while inside each other
MAX_EXPR_NODES = 64  # per condition
MAX_STRING_LITERAL = 256  # a string argument
MAX_DOCSTRING = 1_024
MAX_ABS_NUMBER = 1e9
MAX_NAME = 64
MAX_FUNCTIONS = 32  # composites, main not counted
MAX_PARAMS = 8
MAX_CALL_DEPTH = 8  # main -> composite -> composite ...
MAX_MONITORS = 16
MAX_LABELS = 64
MAX_LOOP_BOUND = 100
MAX_JUMP_BOUND = 50
MAX_HANDLER_RUNS = 20
DEFAULT_EVERY = 0.05
MIN_EVERY, MAX_EVERY = 0.01, 60.0
MAX_STEPS = 10_000

CONTROL = frozenset({"jump", "label", "exit", "retry", "escalate"})
RESERVED = CONTROL | {"main", "monitor", "handler", "bounded", "range"}
NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
