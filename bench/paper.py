"""The FrankenBot paper's own figures, for the column beside each reproduced table.

They are the paper's real-robot numbers (its Tables 1-3), not anything measured here: 10 trials per task or per
anomaly type on a physical arm, with GPT-4.1 as the VLM. Times are seconds.
"""

from __future__ import annotations

# Table 1: FrankenBot's successes out of 10 and mean time per task (VoxPoser and ReKep are other systems: not run).
TABLE1: dict[str, tuple[int, float | None]] = {
    "block_picking": (9, 7.2),
    "block_stacking": (9, 10.5),
    "drawer_closing": (10, 5.3),
    "tea_pouring": (5, 16.8),
    "pen_reorienting": (8, 6.7),
    "trash_sorting": (7, 21.4),
    "toy_storing": (7, 8.9),
    "button_pressing": (10, 5.2),
    "shoes_packing": (6, 20.3),
    "usb_plugging": (2, 44.6),
}
TABLE1_BASELINES = {"VoxPoser": 0.46, "ReKep": 0.55}  # their overall success, for the note under the table

# Table 2: per anomaly type, (success rate, time penalty) for naive rollback, full replan, local LLM, MAH.
TABLE2: dict[str, dict[str, tuple[float, float | None]]] = {
    "object_displacement": {"rollback": (0.45, 0.7), "replan": (1.00, 11.2), "expert": (0.95, 2.8), "mah": (1.00, 0.2)},
    "sensor_noise": {"rollback": (0.50, 0.8), "replan": (1.00, 10.8), "expert": (0.90, 3.1), "mah": (1.00, 0.3)},
    "pose_deviation": {"rollback": (0.40, 0.9), "replan": (0.95, 12.5), "expert": (0.85, 3.5), "mah": (0.95, 0.4)},
    "expected_collision": {"rollback": (0.55, 0.6), "replan": (1.00, 9.7), "expert": (0.92, 2.6), "mah": (1.00, 0.3)},
    "temporary_occlusion": {"rollback": (0.35, 1.0), "replan": (0.90, 13.8), "expert": (0.80, 4.0), "mah": (0.90, 0.5)},
    "gripper_slip": {"rollback": (0.25, 4.7), "replan": (0.95, 14.5), "expert": (0.80, 3.7), "mah": (0.95, 2.6)},
    "partial_drop": {"rollback": (0.30, 4.3), "replan": (0.90, 15.1), "expert": (0.75, 4.2), "mah": (0.90, 2.9)},
    "mid_task_obstruction": {
        "rollback": (0.20, 5.0),
        "replan": (0.85, 16.8),
        "expert": (0.70, 5.0),
        "mah": (0.85, 3.5),
    },
    "topology_change": {"rollback": (0.05, None), "replan": (0.65, 29.8), "expert": (0.60, 10.2), "mah": (0.80, 19.5)},
    "cross_task_conflict": {
        "rollback": (0.00, None),
        "replan": (0.55, 32.1),
        "expert": (0.50, 12.0),
        "mah": (0.75, 22.3),
    },
}

# Table 3: success rate, VLM calls per task, lines of code, generation and execution time.
TABLE3: dict[str, tuple[float, float, int, float, float]] = {
    "full": (0.70, 1.1, 58, 9.2, 12.1),
    "no_memory": (0.267, 5.7, 82, 60.2, 68.4),
    "no_tree": (0.633, 1.3, 112, 12.1, 13.3),
    "no_skill_pool": (0.733, 1.5, 67, 13.8, 15.4),
}
