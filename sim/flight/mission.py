"""AUTO mission execution: starting and restarting the mission, flying each item (takeoff,
waypoints with acceptance and hold time, loiter, land, RTL, DO_/CONDITION_ items), reporting
MISSION_CURRENT / MISSION_ITEM_REACHED through the mission store, and the end of the mission."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import MissionItem
from sim.flight.base import (
    ACCEPTED,
    LANDED_TAKEOFF,
    FloatArray,
    Goal,
    VehicleBase,
)
from sim.personality import Behaviour

# mission items a camera runs (the autopilot forwards them; sim.camera.MISSION_ITEMS)
CAMERA_ITEMS = frozenset(
    {
        mav.MAV_CMD_IMAGE_START_CAPTURE,
        mav.MAV_CMD_IMAGE_STOP_CAPTURE,
        mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
        mav.MAV_CMD_DO_DIGICAM_CONTROL,
    }
)


class MissionMixin(VehicleBase):
    """AUTO mission execution."""

    # set by the swarm: runs the camera items of a mission (sim.camera.Camera.mission_item)
    mission_do_hook: Callable[[MissionItem], object] | None = None

    def _mission_items(self) -> tuple[MissionItem, ...]:
        return self.mission_store.items()

    def _first_seq(self) -> int:
        return 1 if self.p.mission_home_item else 0

    def mission_starts_with_takeoff(self) -> bool:
        items = self._mission_items()
        first = self._first_seq()
        nav = [it for it in items[first:] if it.command < mav.MAV_CMD_NAV_LAST]
        return bool(nav) and nav[0].command == mav.MAV_CMD_NAV_TAKEOFF

    def start_mission(self) -> None:
        """(Re)start the mission at its current item (entering AUTO, arming in AUTO,
        MAV_CMD_MISSION_START)."""
        items = self._mission_items()
        first = self._first_seq()
        self.mission_finished = False
        self.mission_paused = False
        self.mission_item_started_s = None
        self.mission_hold_until_s = None
        self.goal = Goal(pos=self.stop_point(), yaw_rad=self.yaw)
        if len(items) <= first:
            self.mission_state = mav.MISSION_STATE_NO_MISSION
            self.mission_finished = True
            return
        seq = self.mission_store.current_seq()
        if seq < first or seq >= len(items):
            seq = first
        self.mission_seq = seq
        self.mission_state = mav.MISSION_STATE_ACTIVE
        self.mission_store.set_current(seq, self.mission_state)
        self.mission_sub = ""

    def mission_replaced(self) -> None:
        """A new mission was uploaded: AUTO restarts it from the first item."""
        self.mission_speed_m_s = None
        self.mission_state = mav.MISSION_STATE_NOT_STARTED
        if self.mode.behaviour is Behaviour.MISSION:
            self.start_mission()

    def mission_current_changed(self, seq: int) -> None:
        """MISSION_SET_CURRENT from a ground station."""
        self.mission_seq = seq
        self.mission_sub = ""
        self.mission_item_started_s = None
        self.mission_hold_until_s = None
        if self.mode.behaviour is Behaviour.MISSION:
            self.mission_finished = False
            self.mission_state = mav.MISSION_STATE_ACTIVE

    def _item_pos(self, it: MissionItem, default_alt_rel: float | None = None) -> FloatArray:
        """A mission item's position in the NED estimate frame (0/0 lat/lon: here)."""
        pos = self.est_pos
        frame = it.frame
        if frame in (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_ENU):
            n, e, z = it.x / 1e4, it.y / 1e4, float(it.z)
            return np.array([n, e, z]) if frame == mav.MAV_FRAME_LOCAL_NED else np.array([e, n, -z])
        if it.x == 0 and it.y == 0:
            n, e = float(pos[0]), float(pos[1])
        else:
            ned = self.geo.to_ned(it.x / 1e7, it.y / 1e7, self.geo.alt0_m)[0]
            n, e = float(ned[0]), float(ned[1])
        z = float(it.z)
        if frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT):
            down = self.geo.alt0_m - z
        else:  # relative (and terrain, flat world)
            alt = z if (z != 0.0 or default_alt_rel is None) else default_alt_rel
            down = self.home_ned[2] - alt
        return np.array([n, e, down])

    def _mission_update(self) -> None:
        items = self._mission_items()
        if self.mission_finished or not self.armed:
            return
        if self.mission_paused:
            return
        guard = 0
        while guard < 16:  # DO_ items run instantly; at most a few per update
            guard += 1
            if self.mission_seq >= len(items):
                self._mission_end()
                return
            it = items[self.mission_seq]
            if not self._run_item(it):
                return
            if self.rules.reports_item(it) and self.mission_reached_seq != self.mission_seq:
                self.mission_store.item_reached(self.mission_seq)
            self.events.append((self.now, f"mission item {self.mission_seq} done"))
            self.mission_seq += 1
            self.mission_sub = ""
            self.mission_item_started_s = None
            self.mission_hold_until_s = None
            if self.mission_seq < len(items):
                self.mission_store.set_current(self.mission_seq, self.mission_state)
            elif not self.armed:
                self._mission_end()  # landed by the last item
                return
            if not self.armed or self.mode.behaviour is not Behaviour.MISSION:
                return

    def _mission_end(self) -> None:
        self.mission_finished = True
        self.mission_state = mav.MISSION_STATE_COMPLETE
        self.text(mav.MAV_SEVERITY_INFO, self.rules.text.mission_complete)
        self.rules.mission_end(self)
        self.mission_store.set_current(max(len(self._mission_items()) - 1, 0), self.mission_state)

    def _run_item(self, it: MissionItem) -> bool:
        """Fly one mission item; True when it is complete."""
        now = self.now
        cmd = it.command
        if self.mission_item_started_s is None:
            self.mission_item_started_s = now
            self.mission_sub = ""
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            target = self._item_pos(it)
            alt = self.home_ned[2] - target[2]
            if self.mission_sub == "":
                self.mission_sub = "takeoff"
                pos = self.est_pos
                if self.alt_rel_m >= alt - 0.3:
                    return True
                self.goal = Goal(
                    pos=np.array([pos[0], pos[1], target[2]]),
                    yaw_rad=self.yaw,
                    speed_up_m_s=self.rules.takeoff_speed(self),
                )
                if self.landed:
                    self.landed_state = LANDED_TAKEOFF
                    self.flight_started_s = now
            return self.alt_rel_m >= alt - self.rules.alt_radius(self)
        if cmd in (
            mav.MAV_CMD_NAV_WAYPOINT,
            mav.MAV_CMD_NAV_LOITER_TIME,
            mav.MAV_CMD_NAV_LOITER_UNLIM,
            mav.MAV_CMD_NAV_SPLINE_WAYPOINT,
        ):
            if self.landed:
                climb_to = self.rules.mission_takeoff_alt(self)
                if climb_to is None:
                    return False  # ArduCopter: a waypoint does not take off
                target = self.est_pos.copy()
                target[2] = self.home_ned[2] - climb_to
                self.goal = Goal(pos=target, yaw_rad=self.yaw)
                self.landed_state = LANDED_TAKEOFF
                self.flight_started_s = now
                return False
            target = self._item_pos(it, default_alt_rel=self.alt_rel_m)
            if self.mission_sub == "":
                self.mission_sub = "wp"
                yaw = self.rules.waypoint_yaw(self, it)
                face = yaw is None and self.rules.waypoint_faces_travel(self)
                self.goal = Goal(
                    pos=target,
                    yaw_rad=yaw if yaw is not None else self.yaw,
                    face_travel=face,
                    speed_xy_m_s=self.cruise_speed_m_s(),
                )
            if self.mission_hold_until_s is None:
                err = target - self.est_pos
                if not self.rules.waypoint_reached(self, err, it):
                    return False
                if cmd == mav.MAV_CMD_NAV_LOITER_UNLIM:
                    self.mission_hold_until_s = math.inf
                else:
                    self.mission_hold_until_s = now + max(float(it.param1), 0.0)
                if self.mission_hold_until_s > now:
                    # arrival is reported before the hold time, as both autopilots do
                    self.mission_store.item_reached(self.mission_seq)
                    self.mission_reached_seq = self.mission_seq
                    self.goal = Goal(pos=target, yaw_rad=self.yaw)
            return now >= self.mission_hold_until_s
        if cmd == mav.MAV_CMD_NAV_LAND:
            if self.mission_sub == "":
                self.mission_sub = "land"
                target = self._item_pos(it)
                self.land_xy = target[:2].copy()
            if self._land_update():
                self._disarm_landed()
                return True
            return False
        if cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if self.mission_sub == "":
                self.mission_sub = "rtl"
                self._start_rtl()
            if self._rtl_update():
                self._disarm_landed()
                return True
            return False
        if cmd == mav.MAV_CMD_DO_CHANGE_SPEED:
            self._change_speed(float(it.param2))
            return True
        if cmd == mav.MAV_CMD_CONDITION_YAW:
            self.goal.yaw_rad = math.radians(float(it.param1))
            self.goal.face_travel = False
            return True
        if cmd == mav.MAV_CMD_DO_SET_HOME:
            self.set_home(it.param1, it.x / 1e7, it.y / 1e7, float(it.z))
            return True
        hook = self.mission_do_hook
        if hook is not None and cmd in CAMERA_ITEMS:
            hook(it)  # the autopilot hands camera items to its camera (sim.camera)
        # other DO_/CONDITION_ commands: skipped (they have no effect on this vehicle)
        return True

    def set_speed(self, speed_m_s: float) -> int:
        """MAV_CMD_DO_CHANGE_SPEED (param2, m/s): the mission speed, and the speed of the
        current manoeuvre where it has one or in GUIDED; 0 or less leaves it; MAV_RESULT."""
        if not math.isfinite(speed_m_s) or speed_m_s > 100:
            return mav.MAV_RESULT_DENIED
        if speed_m_s > 0:
            self.mission_speed_m_s = float(speed_m_s)
            if self.goal.speed_xy_m_s is not None or self.mode.behaviour is Behaviour.GUIDED:
                self.goal.speed_xy_m_s = float(speed_m_s)
        return ACCEPTED

    def pause_mission(self, pause: bool) -> int:
        """MAV_CMD_DO_PAUSE_CONTINUE: stop where the vehicle can (pause) or fly the current item
        again from its start (continue); only in the mission mode; MAV_RESULT."""
        if self.mode.behaviour is not Behaviour.MISSION:
            return self.p.refuse_result
        if pause:
            self.mission_paused = True
            self.goal = Goal(pos=self.stop_point(), yaw_rad=self.yaw)
        else:
            self.mission_paused = False
            self.mission_sub = ""
            self.mission_hold_until_s = None
        return ACCEPTED

    def _change_speed(self, speed_m_s: float) -> None:
        if math.isfinite(speed_m_s) and speed_m_s > 0:
            self.mission_speed_m_s = speed_m_s
            if self.goal.speed_xy_m_s is not None:
                self.goal.speed_xy_m_s = speed_m_s

    def set_home(self, use_current: float, lat: float, lon: float, alt: float) -> int:
        """MAV_CMD_DO_SET_HOME: here (param1 = 1) or at lat/lon/alt (AMSL)."""
        if use_current >= 0.5:
            self.home_ned = self.est_pos.copy()
        elif all(math.isfinite(x) for x in (lat, lon, alt)) and abs(lat) <= 90 and abs(lon) <= 180:
            home = self.geo.to_ned(lat, lon, alt)[0]
            if (
                not np.isfinite(home).all()
                or float(np.hypot(*(home[:2] - self.est_pos[:2]))) > 50_000.0
            ):
                return mav.MAV_RESULT_DENIED
            self.home_ned = home
        else:
            return mav.MAV_RESULT_DENIED
        self.home_set = True
        self.services.report.home_changed()
        return ACCEPTED
