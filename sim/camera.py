"""A MAVLink camera component on each simulated vehicle (Camera Protocol v2), sans-IO like
:mod:`sim.node`: :meth:`Camera.handle` takes decoded messages, :meth:`Camera.tick` runs the
time-driven part (heartbeat, interval and distance captures), :meth:`Camera.drain` hands out
what to send, which the server encodes with the vehicle's system id and component
``MAV_COMP_ID_CAMERA`` (100). Its configuration and messages: :mod:`sim.camera_messages`; what
an image shows: :mod:`sim.footprint`.

References: the MAVLink camera protocol (https://mavlink.io/en/services/camera.html) and
common.xml (HEARTBEAT ``MAV_TYPE_CAMERA``/``MAV_AUTOPILOT_INVALID``; CAMERA_INFORMATION,
CAMERA_SETTINGS, STORAGE_INFORMATION, CAMERA_CAPTURE_STATUS on MAV_CMD_REQUEST_MESSAGE;
MAV_CMD_IMAGE_START_CAPTURE / IMAGE_STOP_CAPTURE; CAMERA_IMAGE_CAPTURED per image, zero-based
``image_index``); MAVSDK's ``CameraImpl`` and ``MavlinkRequestMessage`` (cameras found by any
component's HEARTBEAT, CAMERA_INFORMATION asked by REQUEST_MESSAGE and, on every second retry,
the deprecated MAV_CMD_REQUEST_CAMERA_INFORMATION; CAMERA_CAPTURE_STATUS, STORAGE_INFORMATION
and CAMERA_SETTINGS polled every 5 s the same way; COMMAND_ACKs must come from the camera's
component id). Answered as the deprecated requests too: REQUEST_CAMERA_INFORMATION (521),
REQUEST_CAMERA_SETTINGS (522), REQUEST_STORAGE_INFORMATION (525),
REQUEST_CAMERA_CAPTURE_STATUS (527), REQUEST_CAMERA_IMAGE_CAPTURE (2002).

Mission items: neither autopilot lets the camera read the mission. PX4's navigator re-emits
camera items as commands to the camera (PX4 docs, "Camera Architecture": PX4 has no handling
for a Camera Protocol v2 camera beyond re-emitting mission camera items); ArduPilot's
``AP_Camera`` runs them in the autopilot and its ``AP_Camera_MAVLinkCamV2`` backend sends the
camera MAV_CMD_IMAGE_START_CAPTURE for each picture (count 1, next sequence number). The stub
hands them to the camera in-process (:meth:`Camera.mission_item`, nothing on the wire):
IMAGE_START_CAPTURE / IMAGE_STOP_CAPTURE as the commands; DO_SET_CAM_TRIGG_DIST (param1
metres, 0 stops; param3 = 1 one picture now) as ``AP_Camera_Backend::update`` and PX4's
``camera_trigger`` measure it, a picture whenever the vehicle is that far (horizontally) from
the last one; DO_DIGICAM_CONTROL param5 = 1 one picture (``AP_Camera::control``).

Commands: those addressed to component 100 are this camera's (anything it does not know is
``UNSUPPORTED``); a command to component 0 (all) is taken only when it is one of the camera's
own (REQUEST_MESSAGE only for a camera message), so that the camera never answers ARM,
TAKEOFF or a request for AUTOPILOT_VERSION beside the autopilot (a ground role that sent to
component 0 takes the first answer of any component). The geotag of each image is the
TRUE pose (position and attitude) at the capture, not the reported one.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from mavswarm.mavlink import command as mcmd
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import MissionItem, coordinate_from_int
from mavswarm.mavlink.targeting import Message
from sim import camera_messages as cm
from sim import footprint as fp
from sim.camera_messages import CameraConfig, Capture, Pose
from sim.clock import SimClock
from sim.flight.mission import CAMERA_ITEMS

CAMERA_COMPONENT_ID = mav.MAV_COMP_ID_CAMERA
ACCEPTED = int(mav.MAV_RESULT_ACCEPTED)
DENIED = int(mav.MAV_RESULT_DENIED)
UNSUPPORTED = int(mav.MAV_RESULT_UNSUPPORTED)
MAX_IMAGES = 2**31 - 1  # image_index and image_count are int32
MISSION_ITEMS = CAMERA_ITEMS  # the mission items the autopilot hands to its camera
CAMERA_MESSAGES = frozenset(
    {
        mav.MAVLINK_MSG_ID_CAMERA_INFORMATION,
        mav.MAVLINK_MSG_ID_CAMERA_SETTINGS,
        mav.MAVLINK_MSG_ID_STORAGE_INFORMATION,
        mav.MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS,
        mav.MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED,
    }
)


class Camera:
    """The camera component of one vehicle. ``pose`` returns the vehicle's true pose now;
    ``pois_neu_m`` (P, 3) are the scenario's PoI; ``on_capture`` is told of every image."""

    def __init__(
        self,
        system_id: int,
        clock: SimClock,
        pose: Callable[[], Pose],
        pois_neu_m: npt.NDArray[np.float64] | None = None,
        config: CameraConfig | None = None,
        on_capture: Callable[[Capture], None] | None = None,
    ) -> None:
        self.system_id = system_id
        self.index = 0  # the vehicle's index in the swarm
        self.clock = clock
        self.pose = pose
        self.pois_neu_m = (
            np.zeros((0, 3)) if pois_neu_m is None else np.asarray(pois_neu_m, float).reshape(-1, 3)
        )
        self.cfg = config or CameraConfig()
        self.on_capture = on_capture
        self.failed = False
        self.captures: list[Capture] = []
        self.photographed: set[int] = set()
        self.next_tick_s = 0.0  # when :meth:`tick` has something to do
        self._next_heartbeat_s = 0.0
        self._interval_s: float | None = None  # interval capture running
        self._remaining: int | None = None  # images left of it (None: until stopped)
        self._next_shot_s = math.inf
        self._trigg_dist_m = 0.0
        self._last_shot_ne: tuple[float, float] | None = None
        self._last_sequence: float | None = None
        self._pending: list[Message] = []
        self._out: list[Message] = []
        self.dispatcher = mcmd.CommandDispatcher()
        handlers: dict[int, Callable[[mcmd.CommandRequest], int]] = {
            mav.MAV_CMD_IMAGE_START_CAPTURE: self._start_capture,
            mav.MAV_CMD_IMAGE_STOP_CAPTURE: self._stop_capture,
            mav.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mav.MAV_CMD_REQUEST_CAMERA_INFORMATION: self._request_legacy,
            mav.MAV_CMD_REQUEST_CAMERA_SETTINGS: self._request_legacy,
            mav.MAV_CMD_REQUEST_STORAGE_INFORMATION: self._request_legacy,
            mav.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS: self._request_legacy,
            mav.MAV_CMD_REQUEST_CAMERA_IMAGE_CAPTURE: self._request_legacy,
            mav.MAV_CMD_SET_CAMERA_MODE: self._set_mode,
        }
        for command, handler in handlers.items():
            self.dispatcher.register(command, _as_reply(handler))
        self.own_commands = frozenset(handlers)
        self.commands = mcmd.CommandServer(
            self._dispatch, system_id=system_id, component_id=CAMERA_COMPONENT_ID
        )

    # -- incoming ----------------------------------------------------------------------------

    def handle(self, msg: Message) -> None:
        """A decoded message from any peer: commands addressed to this camera are answered."""
        if msg.get_type() not in ("COMMAND_LONG", "COMMAND_INT"):
            return
        if msg.target_component == mav.MAV_COMP_ID_ALL and not self._own_broadcast(msg):
            return  # a broadcast the autopilot answers
        self.commands.handle(msg, self.clock.now_s)
        self._out.extend(self.commands.drain())  # the ack first, then what it asked for
        self._flush()

    def _own_broadcast(self, msg: Message) -> bool:
        """Whether a command to all components is one for the camera: its own commands, and
        REQUEST_MESSAGE only for the camera's messages."""
        if msg.command not in self.own_commands:
            return False
        if msg.command == mav.MAV_CMD_REQUEST_MESSAGE:
            return msg.param1 in CAMERA_MESSAGES
        return True

    def _flush(self) -> None:
        self._out.extend(self._pending)
        self._pending.clear()

    def _dispatch(self, req: mcmd.CommandRequest) -> mcmd.CommandReply:
        try:
            return self.dispatcher(req)
        except (ValueError, OverflowError):  # a parameter no number can stand for
            return mcmd.CommandReply(DENIED)

    # -- time --------------------------------------------------------------------------------

    def tick(self) -> None:
        """Heartbeat when due, interval and distance-triggered captures; call at the
        controller rate (it is cheap when :attr:`next_tick_s` is in the future)."""
        now = self.clock.now_s
        if now >= self._next_heartbeat_s:
            self._next_heartbeat_s = now + self.cfg.heartbeat_interval_s
            self._pending.append(self.heartbeat())
        if self._interval_s is not None and now >= self._next_shot_s - 1e-9:
            self._take()
            if self._remaining is not None:
                self._remaining -= 1
            if self._remaining is not None and self._remaining <= 0:
                self._stop_interval()
            else:
                self._next_shot_s += self._interval_s
                if self._next_shot_s < now:  # a slow caller: no burst of catch-up images
                    self._next_shot_s = now + self._interval_s
        if self._trigg_dist_m > 0:
            here = self.pose().neu_m
            last = self._last_shot_ne
            if last is None or math.hypot(here[0] - last[0], here[1] - last[1]) >= (
                self._trigg_dist_m
            ):
                self._take()
        self.next_tick_s = (
            now if self._trigg_dist_m > 0 else min(self._next_heartbeat_s, self._next_shot_s)
        )
        self._flush()

    def drain(self) -> list[Message]:
        out, self._out = self._out, []
        return out

    def has_queued(self) -> bool:
        """Whether :meth:`drain` would return something."""
        return bool(self._out)

    # -- mission items (handed over by the autopilot) ----------------------------------------

    def mission_item(self, it: MissionItem) -> int:
        """Run a camera mission item (:data:`MISSION_ITEMS`); the MAV_RESULT it would have got
        as a command (a refused item changes nothing, the mission goes on)."""
        try:
            return self._mission_item(it)
        finally:
            self._flush()

    def _mission_item(self, it: MissionItem) -> int:
        cmd = it.command
        if cmd not in MISSION_ITEMS:
            return UNSUPPORTED
        if cmd == mav.MAV_CMD_IMAGE_START_CAPTURE:
            return self._start(float(it.param2), float(it.param3), float(it.param4))
        if cmd == mav.MAV_CMD_IMAGE_STOP_CAPTURE:
            self._stop_interval()
            return ACCEPTED
        if cmd == mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST:
            return self.set_trigger_distance(float(it.param1), float(it.param3))
        if cmd == mav.MAV_CMD_DO_DIGICAM_CONTROL:
            if coordinate_from_int(it.frame, it.x) == 1.0:  # param5: shot
                self._take()
            return ACCEPTED
        return UNSUPPORTED

    def set_trigger_distance(self, distance_m: float, trigger_now: float = 0.0) -> int:
        """DO_SET_CAM_TRIGG_DIST: a picture every ``distance_m`` of horizontal travel (0
        stops); ``trigger_now`` = 1 also takes one at once."""
        if not (math.isfinite(distance_m) and 0.0 <= distance_m <= 100_000.0):
            return DENIED
        self._trigg_dist_m = float(distance_m)
        if trigger_now == 1.0:
            self._take()
        elif distance_m > 0 and self._last_shot_ne is None:
            here = self.pose().neu_m
            self._last_shot_ne = (here[0], here[1])  # the first picture after one distance
        self.next_tick_s = self.clock.now_s
        return ACCEPTED

    # -- the command handlers ----------------------------------------------------------------

    def _start_capture(self, req: mcmd.CommandRequest) -> int:
        if not (req.param1 == 0 or req.param1 == CAMERA_COMPONENT_ID):
            return DENIED  # another camera (0: all, else a component id)
        return self._start(req.param2, req.param3, req.param4)

    def _start(self, interval_s: float, count: float, sequence: float) -> int:
        """IMAGE_START_CAPTURE: ``count`` 1 is one picture now (``sequence`` > 0 repeated: the
        same capture again, not taken twice); otherwise ``count`` pictures (0: until stopped)
        every ``interval_s``, the first now."""
        if not (math.isfinite(count) and 0 <= count <= MAX_IMAGES and count == int(count)):
            return DENIED
        if count == 1:
            if math.isfinite(sequence) and sequence > 0 and sequence == self._last_sequence:
                return ACCEPTED  # a retransmission of the capture just taken
            self._last_sequence = sequence if math.isfinite(sequence) else None
            self._take()
            return ACCEPTED
        if not (math.isfinite(interval_s) and self.cfg.min_interval_s <= interval_s <= 86_400.0):
            return DENIED
        self._interval_s = float(interval_s)
        self._remaining = int(count) - 1 if count > 0 else None
        self._take()  # the first at once
        self._next_shot_s = self.clock.now_s + self._interval_s
        self.next_tick_s = min(self.next_tick_s, self._next_shot_s)
        return ACCEPTED

    def _stop_capture(self, req: mcmd.CommandRequest) -> int:
        self._stop_interval()
        return ACCEPTED

    def _stop_interval(self) -> None:
        self._interval_s = None
        self._remaining = None
        self._next_shot_s = math.inf

    def _set_mode(self, req: mcmd.CommandRequest) -> int:
        # MAV_CMD_SET_CAMERA_MODE param2: CAMERA_MODE; this camera has the image mode only
        return ACCEPTED if req.param2 == mav.CAMERA_MODE_IMAGE else DENIED

    def _request_message(self, req: mcmd.CommandRequest) -> int:
        msgid = req.param1
        if not (math.isfinite(msgid) and msgid == int(msgid)):
            return DENIED
        return self._send_requested(int(msgid), req.param2)

    def _request_legacy(self, req: mcmd.CommandRequest) -> int:
        cmd = req.command
        if cmd == mav.MAV_CMD_REQUEST_CAMERA_IMAGE_CAPTURE:  # param1: the image index
            return self._send_requested(mav.MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED, req.param1)
        if cmd == mav.MAV_CMD_REQUEST_STORAGE_INFORMATION:  # param1 storage id, param2 request
            flag, arg = req.param2, req.param1
        else:
            flag, arg = req.param1, 0.0
        if flag not in (0.0, 1.0):
            return DENIED  # "values not equal to 0 or 1 are invalid"
        if flag == 0.0:
            return ACCEPTED
        msgid = {
            mav.MAV_CMD_REQUEST_CAMERA_INFORMATION: mav.MAVLINK_MSG_ID_CAMERA_INFORMATION,
            mav.MAV_CMD_REQUEST_CAMERA_SETTINGS: mav.MAVLINK_MSG_ID_CAMERA_SETTINGS,
            mav.MAV_CMD_REQUEST_STORAGE_INFORMATION: mav.MAVLINK_MSG_ID_STORAGE_INFORMATION,
            mav.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS: mav.MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS,
        }[cmd]
        return self._send_requested(msgid, arg)

    def _send_requested(self, msgid: int, arg: float) -> int:
        if msgid == mav.MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED:
            if not (math.isfinite(arg) and arg == int(arg)):
                return DENIED
            k = int(arg)
            if not 0 <= k < len(self.captures):
                return DENIED  # no such image
            self._pending.append(self._image_captured(self.captures[k]))
            return ACCEPTED
        if msgid == mav.MAVLINK_MSG_ID_STORAGE_INFORMATION and arg not in (0.0, 1.0):
            return DENIED  # storage id: 0 all, 1 the only card
        builders: dict[int, Callable[[], Message]] = {
            mav.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            mav.MAVLINK_MSG_ID_CAMERA_INFORMATION: self.information,
            mav.MAVLINK_MSG_ID_CAMERA_SETTINGS: self.settings,
            mav.MAVLINK_MSG_ID_STORAGE_INFORMATION: self.storage,
            mav.MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS: self.capture_status,
        }
        build_msg = builders.get(msgid)
        if build_msg is None:
            return UNSUPPORTED  # e.g. VIDEO_STREAM_INFORMATION: no video
        self._pending.append(build_msg())
        return ACCEPTED

    # -- capturing ---------------------------------------------------------------------------

    def _take(self) -> None:
        index = len(self.captures)
        if index >= MAX_IMAGES:
            return
        pose = self.pose()
        cam = np.array(pose.neu_m)
        lens = self.cfg.lens
        seen = fp.covered(cam, pose.roll_rad, pose.pitch_rad, pose.yaw_rad, self.pois_neu_m, lens)
        corners = fp.ground_footprint(cam, pose.roll_rad, pose.pitch_rad, pose.yaw_rad, lens)
        capture = Capture(
            index=index,
            t_s=self.clock.now_s,
            pose=pose,
            pois=tuple(int(k) for k in np.nonzero(seen)[0]),
            footprint_ne_m=(
                None if corners is None else tuple((float(n), float(e)) for n, e in corners)
            ),
            file_url=f"file:///DCIM/{self.system_id:03d}/IMG_{index:05d}.JPG",
        )
        self.captures.append(capture)
        self.photographed.update(capture.pois)
        self._last_shot_ne = (pose.neu_m[0], pose.neu_m[1])
        self._pending.append(self._image_captured(capture))
        self._pending.append(cm.camera_trigger(self.clock.time_usec, index))
        if self.on_capture is not None:
            self.on_capture(capture)

    # -- messages ----------------------------------------------------------------------------

    def heartbeat(self) -> Message:
        return cm.heartbeat()

    def information(self) -> Message:
        return cm.information(self.cfg, self.clock.time_boot_ms)

    def settings(self) -> Message:
        return cm.settings(self.clock.time_boot_ms)

    def storage(self) -> Message:
        return cm.storage(self.cfg, self.clock.time_boot_ms, len(self.captures))

    def capture_status(self) -> Message:
        return cm.capture_status(
            self.cfg, self.clock.time_boot_ms, self._interval_s, len(self.captures)
        )

    def _image_captured(self, c: Capture) -> Message:
        clock = self.clock
        return cm.image_captured(c, clock.unix_usec - round((clock.now_s - c.t_s) * 1e6))


def _as_reply(handler: Callable[[mcmd.CommandRequest], int]) -> mcmd.Handler:
    def reply(req: mcmd.CommandRequest) -> mcmd.CommandReply:
        return mcmd.CommandReply(int(handler(req)))

    return reply


# -- the swarm's side: one camera per vehicle ---------------------------------------------------


class CameraHost(Protocol):
    """What :func:`attach_cameras` reads of the swarm (:class:`sim.swarm.Swarm` is one)."""

    clock: SimClock
    scenario: Any
    geo: Any
    state: Any
    roll_rad: npt.NDArray[np.float64]
    pitch_rad: npt.NDArray[np.float64]
    vehicles: Any
    log: Any

    def fault(self, v: Any, where: str, exc: BaseException, *, fatal: bool = False) -> None: ...


def truth_pose(host: CameraHost, index: int) -> Pose:
    """Vehicle ``index``'s true pose now (position without the GPS error)."""
    ned = host.state.pos_ned_m[index]
    lat, lon, alt = host.geo.to_geodetic(ned[None])
    home_down = float(host.vehicles[index].home_ned[2])
    return Pose(
        neu_m=(float(ned[0]), float(ned[1]), float(-ned[2])),
        lat_deg=float(lat[0]),
        lon_deg=float(lon[0]),
        alt_amsl_m=float(alt[0]),
        rel_alt_m=home_down - float(ned[2]),
        roll_rad=float(host.roll_rad[index]),
        pitch_rad=float(host.pitch_rad[index]),
        yaw_rad=float(host.state.yaw_rad[index]),
    )


def attach_cameras(host: CameraHost) -> list[Camera]:
    """One camera per vehicle; each vehicle's mission hands its camera items over
    (``mission_do_hook``) and every image goes to the flight log."""
    scenario = host.scenario
    pois = scenario.poi_array() if scenario is not None else None
    cameras = []
    for i, v in enumerate(host.vehicles):
        sysid = v.system_id
        cam = Camera(
            sysid,
            host.clock,
            partial(truth_pose, host, i),
            pois,
            on_capture=partial(host.log.capture, v),
        )
        cam.index = i
        v.mission_do_hook = _mission_hook(host, v, cam)
        cameras.append(cam)
    return cameras


def _mission_hook(host: CameraHost, v: Any, cam: Camera) -> Callable[[MissionItem], int | None]:
    """The vehicle's mission (and ArduCopter's camera commands) hand camera items to ``cam``;
    the MAV_RESULT, or None when the camera is silent. A fault there silences the camera
    (logged through the swarm), never the vehicle that runs the mission."""

    def run(it: MissionItem) -> int | None:
        if cam.failed:
            return None
        try:
            return cam.mission_item(it)
        except Exception as exc:
            cam.failed = True
            host.fault(v, f"running camera mission item {it.command}", exc)
            return None

    return run
