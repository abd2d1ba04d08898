"""Cerebellum: runs the cortex's program against the brainstem and handles anomalies locally first.

core.py is the task loop and its bus side (task requests, programs, events and the result); senses.py the
robot's streams (info, state, scene metadata) and the waits on them; het_runner.py the HET state machine with the
program's monitors (tier 1); skills/ the skill library, composed of the robot's primitives, and actions.py its
runner over the bus (each primitive a preemptible goal, each look an observation); world.py the world view the
predicates see (what each locate learnt, which perceived positions are trusted); postconditions.py the
held-object check after carrying skills; tiers.py tier 2 (the anomaly expert's recovery edited into the tree) and
the tier-2/3 budget; report.py the anomaly records, their pairing with the injections, and the TaskResult.
"""
