"""The brain's perception: objects from the camera's colour and depth frames, its calibration and the robot's own
mask alone, as a real robot finds them (no simulator here: a test says so).

calibration (the camera's intrinsics and pose), plane (the table from depth), colour (classes per pixel),
catalogue (what the workcell knows of each object), geometry (the per-object measurements, shared with the
segmentation oracle in sim.perception), pipeline (the whole frame to objects, with tracking).
"""

from services.perception.calibration import Calibration
from services.perception.catalogue import Entry, known_catalogue
from services.perception.pipeline import RGBDPerception

__all__ = ["Calibration", "Entry", "RGBDPerception", "known_catalogue"]
