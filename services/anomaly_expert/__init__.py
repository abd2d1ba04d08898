"""The local anomaly expert (MAH tier 2), the cerebellum's helper: cheap diagnosis of a failed skill.

The executor asks it on `fb/expert/diagnose` before it bothers the cortex. core.py holds the rule engine
(which failures a re-organized call sequence fixes, and the recovery steps; the rest is escalated to
tier 3), llm.py the optional small language model behind an OpenAI-compatible endpoint (FB_EXPERT_BASE_URL),
which the rules stand in for whenever it cannot answer; __main__.py serves the queries.
"""
