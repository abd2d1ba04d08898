"""Robot-sim service: reads the settings, builds the brainstem's core (core.py) and runs it on the bus."""

from __future__ import annotations

from services.robot_sim.core import RobotSim, RobotSimConfig
from shared.bus import Bus
from shared.bus.service import run
from shared.settings import Settings


# Shaped like the executor's make() on purpose: each shell maps the settings onto its own core's config.
def make(bus: Bus, settings: Settings) -> RobotSim:
    return RobotSim(
        bus,
        RobotSimConfig(
            robot=settings.robot_id,
            width=settings.sim_width,
            height=settings.sim_height,
            realtime=settings.sim_realtime,
            state_hz=settings.sim_state_hz,
            camera_hz=settings.sim_camera_hz,
            scene_hz=settings.sim_scene_hz,
            rest_scene_hz=settings.sim_rest_scene_hz,
            lockstep=settings.sim_lockstep,
            lockstep_ahead=settings.sim_lockstep_ahead,
            lockstep_timeout_s=settings.sim_lockstep_timeout_s,
        ),
    )


if __name__ == "__main__":
    run("robot-sim", make, RobotSim.ROLE)
