"""Physics glue: the parameter-derived limits and the per-step targets this vehicle writes
into its row of the swarm's physics arrays (:class:`sim.services.Body`)."""

from __future__ import annotations

import math

import numpy as np

from mavswarm.mavlink.dialect import mavlink as mav
from sim.flight.base import (
    LANDED_ON_GROUND,
    VehicleBase,
)


class ActuationMixin(VehicleBase):
    """Limits and targets rows."""

    def apply_limits(self) -> None:
        """Write the parameter-derived limits into this vehicle's row of the limit arrays."""
        lim = self.body.limits
        i = self.i
        (
            lim.speed_xy_m_s[i],
            lim.speed_up_m_s[i],
            lim.speed_dn_m_s[i],
            lim.accel_xy_m_s2[i],
            lim.accel_z_m_s2[i],
            lim.yaw_rate_rad_s[i],
        ) = self.rules.limits(self)

    def set_param(self, name: str, value: float) -> bool:
        """A parameter write (PARAM_SET, through the core's ParamServer veto): refused outside
        the published range (ArduCopter also says ``Param write denied (NAME)``), else stored
        and the limits follow; True when taken."""
        if name not in self.params:
            return False
        if self.p.param_spec(name).problem(float(value)) is not None:
            denied = self.rules.text.param_denied
            if denied is not None:
                self.text(mav.MAV_SEVERITY_WARNING, denied.format(name=name))
            return False
        self.params[name] = float(value)
        self.apply_limits()
        if name.startswith("SIM_"):
            self.sim_params_changed()
        return True

    def _write_targets(self) -> None:
        lim = self.body.limits
        t = self.body.targets
        i = self.i
        t.motors_on[i] = self.armed and not self.thrust_lost  # a failed motor: it falls
        g = self.goal
        est = self.est_pos
        if not self.armed or (self.landed and self.landed_state == LANDED_ON_GROUND):
            t.pos_mask[i] = False
            t.vel_ned_m_s[i] = 0.0
            if self.armed:
                t.vel_ned_m_s[i, 2] = 0.3  # idle thrust keeps it pressed to the ground
            t.yaw_rate_mode[i] = False
            t.yaw_rad[i] = self.yaw
            return
        if g.pos is not None:
            t.pos_ned_m[i] = g.pos
            t.pos_mask[i] = g.pos_mask
        else:
            t.pos_mask[i] = False
        t.vel_ned_m_s[i] = 0.0 if g.vel is None else g.vel
        t.speed_xy_m_s[i] = g.speed_xy_m_s if g.speed_xy_m_s else lim.speed_xy_m_s[i]
        t.speed_up_m_s[i] = g.speed_up_m_s if g.speed_up_m_s else lim.speed_up_m_s[i]
        t.speed_dn_m_s[i] = lim.speed_dn_m_s[i]
        if g.vel is not None and not g.pos_mask[2] and g.vel[2] > 0:
            t.speed_dn_m_s[i] = max(float(g.vel[2]), float(lim.speed_dn_m_s[i]))
        if g.yaw_rate_rad_s is not None:
            t.yaw_rate_mode[i] = True
            t.yaw_rate_rad_s[i] = g.yaw_rate_rad_s
        else:
            t.yaw_rate_mode[i] = False
            yaw = g.yaw_rad if g.yaw_rad is not None else self.yaw
            if g.face_travel and g.pos is not None:
                d = g.pos[:2] - est[:2]
                if float(np.hypot(d[0], d[1])) > 2.0:
                    yaw = math.atan2(d[1], d[0])
                    g.yaw_rad = yaw
            t.yaw_rad[i] = yaw
