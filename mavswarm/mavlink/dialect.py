"""The MAVLink dialect used everywhere in mavswarm: pymavlink's generated ``ardupilotmega``
(which includes ``common``), MAVLink 2 wire format.

Import it as ``from mavswarm.mavlink.dialect import mavlink as mav``.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAVLinkMessage = mavlink.MAVLink_message

__all__ = ["MAVLinkMessage", "mavlink"]
