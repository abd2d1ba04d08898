"""Rules of the anomaly expert: which skill failures a reorganized call sequence can fix, the rest escalated.

The rules: a failed grasp is re-located and grasped again; an object lost while carried (slip, drop) is
located, grasped again, lifted and the step that lost it redone. Everything else is escalated to the cortex (tier 3).
"""

from __future__ import annotations

from shared.messages import DiagnoseRequest, Diagnosis

RETRYABLE_GRASP_REASONS = ("nothing between the fingers", "nothing grasped", "not grasped", "slipped")


def diagnose(req: DiagnoseRequest) -> Diagnosis:
    if req.held and "no longer held" in req.reason:
        # Slip or drop: pick the object up again where it fell, then redo the step that lost it.
        redo = {"skill": req.skill, "args": dict(req.params)}
        # Lifted first, unless the lift is the step redone: a carry from where it was grasped would sweep it
        # through the table or the container's wall (a move to above the container starts at the fingers' level).
        lift = [] if req.skill == "lift" else [{"skill": "lift", "args": {}}]
        return Diagnosis(
            action="reorganize",
            reason=f"{req.held} was lost during {req.skill}; locate it, grasp it again and redo {req.skill}",
            steps=[
                {"skill": "open_gripper", "args": {}},
                {"skill": "home", "args": {}},  # out of the camera's view: the object fell under the gripper
                {"skill": "locate", "args": {"object": req.held}},
                {"skill": "move_above", "args": {"object": req.held}},
                {"skill": "grasp", "args": {"object": req.held}},
                *lift,
                redo,
            ],
        )
    obj = req.params.get("object")
    if req.skill == "grasp" and isinstance(obj, str) and any(r in req.reason for r in RETRYABLE_GRASP_REASONS):
        return Diagnosis(
            action="reorganize",
            reason=f"grasp of {obj} failed ({req.reason}); re-locate and grasp again",
            steps=[
                {"skill": "open_gripper", "args": {}},
                {"skill": "home", "args": {}},  # the arm above the object hides it from the camera
                {"skill": "locate", "args": {"object": obj}},
                {"skill": "move_above", "args": {"object": obj}},
                {"skill": "grasp", "args": {"object": obj}},
            ],
        )
    return Diagnosis(action="escalate", reason=f"{req.skill} failed ({req.reason}): outside the local rules")
