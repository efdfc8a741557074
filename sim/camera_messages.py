"""What the camera component (:mod:`sim.camera`) is and sends: its configuration, the pose
and record of an image, and its MAVLink messages, built from them (saturated through
:func:`sim.wire.build` like every message of the stub).

References: MAVLink common.xml and the camera protocol (https://mavlink.io/en/services/camera.html):
HEARTBEAT of a camera (``MAV_TYPE_CAMERA``, ``MAV_AUTOPILOT_INVALID``); CAMERA_INFORMATION (lens,
sensor and resolution, ``CAMERA_CAP_FLAGS_CAPTURE_IMAGE``, an empty ``cam_definition_uri``: no
definition file); CAMERA_SETTINGS (``CAMERA_MODE_IMAGE``, zoom and focus unknown: NaN);
STORAGE_INFORMATION (MiB); CAMERA_CAPTURE_STATUS (``image_status`` 0 idle, 2 interval set);
CAMERA_IMAGE_CAPTURED (degE7, mm, quaternion w x y z, zero-based ``image_index``,
``capture_result`` 1 for success; ``camera_id`` is unused, the component id names the camera);
CAMERA_TRIGGER (``seq`` the image index).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.targeting import Message
from sim import footprint as fp
from sim.wire import build


@dataclass(frozen=True)
class CameraConfig:
    lens: fp.Lens = field(default_factory=fp.Lens)
    vendor: str = "mavswarm"
    model: str = "sim nadir camera"
    firmware_version: int = 0x00000001  # major | minor << 8 | patch << 16 | dev << 24
    min_interval_s: float = 0.5  # shortest time between two interval captures
    storage_mib: float = 32768.0  # a 32 GiB card
    image_mib: float = 4.0
    heartbeat_interval_s: float = 1.0


@dataclass(frozen=True)
class Pose:
    """Where the camera is when it takes a picture (the truth)."""

    neu_m: tuple[float, float, float]  # north, east, alt above home (ground 0)
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    rel_alt_m: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float


@dataclass(frozen=True)
class Capture:
    """One image: its index, time, pose, the scenario PoI it shows (indices) and its ground
    footprint (four north/east corners, None when the horizon is in the image)."""

    index: int
    t_s: float
    pose: Pose
    pois: tuple[int, ...]
    footprint_ne_m: tuple[tuple[float, float], ...] | None
    file_url: str


def heartbeat() -> Message:
    return build(
        mav.MAVLink_heartbeat_message,
        mav.MAV_TYPE_CAMERA,
        mav.MAV_AUTOPILOT_INVALID,
        0,
        0,
        mav.MAV_STATE_ACTIVE,
        3,
    )


def information(c: CameraConfig, time_boot_ms: int) -> Message:
    lens = c.lens
    return build(
        mav.MAVLink_camera_information_message,
        time_boot_ms,
        list(c.vendor.encode()[:32].ljust(32, b"\0")),
        list(c.model.encode()[:32].ljust(32, b"\0")),
        c.firmware_version,
        lens.focal_length_mm,
        lens.sensor_h_mm,
        lens.sensor_v_mm,
        lens.resolution_h_px,
        lens.resolution_v_px,
        0,
        mav.CAMERA_CAP_FLAGS_CAPTURE_IMAGE,
        0,
        b"",  # no camera definition file
    )


def settings(time_boot_ms: int) -> Message:
    return build(
        mav.MAVLink_camera_settings_message,
        time_boot_ms,
        mav.CAMERA_MODE_IMAGE,
        optional={"zoomLevel": math.nan, "focusLevel": math.nan},
    )


def used_mib(c: CameraConfig, images: int) -> float:
    return min(images * c.image_mib, c.storage_mib)


def storage(c: CameraConfig, time_boot_ms: int, images: int) -> Message:
    used = used_mib(c, images)
    return build(
        mav.MAVLink_storage_information_message,
        time_boot_ms,
        1,
        1,
        mav.STORAGE_STATUS_READY,
        c.storage_mib,
        used,
        c.storage_mib - used,
        90.0,
        60.0,
        optional={"type": mav.STORAGE_TYPE_MICROSD, "name": b"sim"},
    )


def capture_status(
    c: CameraConfig, time_boot_ms: int, interval_s: float | None, images: int
) -> Message:
    return build(
        mav.MAVLink_camera_capture_status_message,
        time_boot_ms,
        0 if interval_s is None else 2,  # idle / interval capture set
        0,
        0.0 if interval_s is None else interval_s,
        0,
        c.storage_mib - used_mib(c, images),
        optional={"image_count": images},
    )


def image_captured(c: Capture, time_utc_us: int) -> Message:
    p = c.pose
    return build(
        mav.MAVLink_camera_image_captured_message,
        round(c.t_s * 1000),
        time_utc_us,
        0,  # camera_id: unused, the component id tells the camera
        round(p.lat_deg * 1e7),
        round(p.lon_deg * 1e7),
        round(p.alt_amsl_m * 1000),
        round(p.rel_alt_m * 1000),
        list(fp.quaternion(p.roll_rad, p.pitch_rad, p.yaw_rad)),
        c.index,
        1,  # capture_result: success
        c.file_url.encode()[:205],
    )


def camera_trigger(time_usec: int, index: int) -> Message:
    return build(mav.MAVLink_camera_trigger_message, time_usec, index)
