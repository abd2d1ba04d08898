"""Anomaly injection: ten types that change the simulation (or what its camera sees), with ground-truth labels.

- `registry`: the `AnomalyType` table `ANOMALIES`, `@register_anomaly`, parameter validation (the bus's
  ParamSpec, checked by shared.params), `Effect` (what an injection leaves running) and `Injected` (what it did).
- `placement`: the geometry injections use: footprints, free spots on the table, goal sites, the focus object.
- Families, imported here (importing one registers its types): `grasp` (gripper slip, partial drop),
  `objects` (displacement, pose deviation, topology change, cross-task conflict), `obstacles` (expected
  collision, mid-task obstruction), `perception` (sensor noise, temporary occlusion).
- `injection`: the episode's schedule (`Injector`): specs checked when scheduled, fired inside tick(), labels.
"""

from sim.anomalies import grasp, objects, obstacles, perception  # noqa: F401  (importing them registers the types)
from sim.anomalies.registry import (
    ANOMALIES,
    CLASSES,
    AnomalyType,
    Effect,
    Injected,
    anomaly_names,
    anomaly_specs,
    get_anomaly,
    register_anomaly,
    validate_args,
)

__all__ = [
    "ANOMALIES",
    "CLASSES",
    "AnomalyType",
    "Effect",
    "Injected",
    "anomaly_names",
    "anomaly_specs",
    "get_anomaly",
    "register_anomaly",
    "validate_args",
]
