"""Rules of the anomaly expert: which skill failures a reorganized call sequence can fix, the rest escalated.

This first rule set retries a failed grasp once by re-locating the object; everything else is escalated
to the cortex (tier 3).
"""

from __future__ import annotations

from shared.messages import DiagnoseRequest, Diagnosis

RETRYABLE_GRASP_REASONS = ("nothing between the fingers", "not grasped", "slipped")


def diagnose(req: DiagnoseRequest) -> Diagnosis:
    obj = req.params.get("object")
    if req.skill == "grasp" and isinstance(obj, str) and any(r in req.reason for r in RETRYABLE_GRASP_REASONS):
        return Diagnosis(
            action="reorganize",
            reason=f"grasp of {obj} failed ({req.reason}); re-locate and grasp again",
            steps=[
                {"skill": "open_gripper", "args": {}},
                {"skill": "locate", "args": {"object": obj}},
                {"skill": "move_above", "args": {"object": obj}},
                {"skill": "grasp", "args": {"object": obj}},
            ],
        )
    return Diagnosis(action="escalate", reason=f"{req.skill} failed ({req.reason}): outside the local rules")
