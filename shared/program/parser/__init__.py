"""Program text -> HetProgram: the full FrankenBot program language, parsed with `ast`, never executed.

A program is top-level `def`s only:

    @monitor(every=0.05)                 # a tier-1 monitor: one `return <condition>`
    def red_moved():
        return moved("red_block", 0.02)

    @handler(red_moved, max_runs=3)      # its recovery; ends in retry() unless it ends otherwise
    def relocate_red():
        locate("red_block")
        retry()

    def pick_up(obj):                    # a composite operation, called like a skill; obj bound at call time
        locate(obj)
        grasp(obj)

    def main():                          # required; where execution starts
        label("start")
        for _ in range(3):               # bounded loop -> IF + JUMP
            pick_up("red_block")
            if holding("red_block"):
                break
        while bounded(not on_top("red_block", "blue_block"), 5):   # while: default bound 10
            place_on("red_block", "blue_block")
        if not holding("red_block") and count("block") < 2:
            jump("start")                # bounded: max_jumps=5 unless given
        exit()

Statements: skill calls, composite calls, `if`/`elif`/`else`, `for _ in range(N)`, `while cond`, `break`,
`continue`, `pass`, `label("name")`, `jump("name" [, max_jumps=N])`, `exit()`, `retry()` (handlers only),
`escalate("reason")`, docstrings. Conditions: predicates of shared/program/predicates.py with not/and/or, comparisons,
+ - * / and literals. Arguments of skill and composite calls: literals, or parameters of the enclosing composite.

Jump targets: a `label("name")` statement (names are unique in the program), or the name of the enclosing
function (`jump("main")` restarts main). A function jumps to its own labels only; a handler may also jump to
main's labels and to "main" (the executor then unwinds the interrupted call stack).

Anything else is a ProgramParseError naming the line and column (1-based). Nothing is executed or imported.
"""

from shared.program.parser.toplevel import parse_het

__all__ = ["parse_het"]
