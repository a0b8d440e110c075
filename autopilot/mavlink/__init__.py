"""MAVLink protocol services of the autopilot, as socket-free cores.

* :mod:`autopilot.mavlink.params` - parameter registry, PARAM_* protocol core, parameter
  file, the X-Cell parameter table.
* :mod:`autopilot.mavlink.mission` - mission/fence/rally data model, store and the
  MISSION_* protocol core, mission files per instance.
* :mod:`autopilot.mavlink.missionfiles` - QGroundControl ``.plan`` and ``QGC WPL 110`` files.

Every service has ``handle(msg, now_s) -> list[message]`` for decoded pymavlink messages and
``tick(now_s) -> list[message]`` for pacing, retries and timeouts; the process shell sends
the returned messages (replies carry the requester's ids in their target fields; messages
without target fields are broadcast on every GCS link).
"""

from autopilot.mavlink.mission import (
    MissionItem,
    MissionService,
    MissionStorage,
    MissionStore,
)
from autopilot.mavlink.missionfiles import MissionFileError, MissionPlan
from autopilot.mavlink.params import (
    ParamDef,
    ParamFile,
    ParamRegistry,
    ParamService,
    standard_param_defs,
    standard_registry,
)

__all__ = [
    "MissionFileError",
    "MissionItem",
    "MissionPlan",
    "MissionService",
    "MissionStorage",
    "MissionStore",
    "ParamDef",
    "ParamFile",
    "ParamRegistry",
    "ParamService",
    "standard_param_defs",
    "standard_registry",
]
