"""The RGB-D perception pipeline: objects from the colour and depth frames alone, as a real robot finds them.

calibration (the camera's intrinsics and pose), plane (the table from depth), colour (classes per pixel),
catalogue (what the workcell knows of each object), geometry (the per-object measurements, shared with the
segmentation oracle in sim.perception), pipeline (the whole frame to objects, with tracking).
"""

from sim.vision.calibration import Calibration
from sim.vision.catalogue import Entry, entry, known_catalogue, table_rgb
from sim.vision.pipeline import RGBDPerception

__all__ = ["Calibration", "Entry", "RGBDPerception", "entry", "known_catalogue", "table_rgb"]
