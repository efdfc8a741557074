"""Defaults that each autopilot's SITL start-up sets over the firmware defaults, for the
parameters of the generated tables that the personalities' hand entries do not set.

- PX4: ``ROMFS/px4fmu_common/init.d/rc.mc_defaults`` (``param set-default MAV_TYPE 2``, the
  quadrotor the stub's HEARTBEAT reports).
- ArduCopter: ``Tools/autotest/default_params/copter.parm`` (``BATT_MONITOR 4``, analog voltage
  and current: SITL's simulated battery, which the stub also simulates).
"""

from __future__ import annotations

PX4_SITL_DEFAULTS: tuple[tuple[str, float], ...] = (("MAV_TYPE", 2.0),)
COPTER_SITL_DEFAULTS: tuple[tuple[str, float], ...] = (("BATT_MONITOR", 4.0),)
