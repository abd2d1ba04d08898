"""Cerebellum: runs the cortex's program against the brainstem and handles anomalies locally first.

core.py is the task loop and its bus side (task requests, programs, skill goals, the robot's streams,
events and the result); het_runner.py the HET state machine with the program's monitors (tier 1);
actions.py the preemptible skill client; world.py the world view the predicates see (what each locate
learnt, which perceived positions are trusted); postconditions.py the held-object check after carrying
skills; tiers.py tier 2 (the anomaly expert's recovery edited into the tree) and the tier-2/3 budget;
report.py the anomaly records, their pairing with the injections, and the TaskResult.
"""
