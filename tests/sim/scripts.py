"""The per-scene skill programs live in sim.scripts (the benchmark uses them too); re-exported here."""

from sim.scripts import SCRIPTS

__all__ = ["SCRIPTS"]
