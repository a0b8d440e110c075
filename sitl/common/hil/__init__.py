"""HIL link between the SITL and the autopilot: MAVLink 2 codec (see :mod:`sitl.common.hil.codec`)."""

from sitl.common.hil.codec import (
    AUTOPILOT_COMPONENT_ID,
    SITL_COMPONENT_ID,
    ActuatorControls,
    Heartbeat,
    HilEncoder,
    HilGpsFix,
    HilReceiver,
    HilSensorSample,
    HilStateQuaternion,
    LinkStats,
    SensorReceiver,
    autopilot_encoder,
    autopilot_identity,
    sitl_encoder,
    sitl_identity,
)

__all__ = [
    "AUTOPILOT_COMPONENT_ID", "SITL_COMPONENT_ID", "ActuatorControls", "Heartbeat", "HilEncoder",
    "HilGpsFix", "HilReceiver", "HilSensorSample", "HilStateQuaternion", "LinkStats",
    "SensorReceiver", "autopilot_encoder", "autopilot_identity", "sitl_encoder", "sitl_identity",
]
