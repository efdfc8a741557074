"""What a downward-looking camera fixed to a multicopter sees: its field of view from the lens
and sensor, the ground footprint of one image on flat ground, and which points of interest an
image covers. Pure functions on numpy arrays (no MAVLink, no state).

Geometry. The camera is fixed to the body, looking straight down (no gimbal): the image's
"up" is the vehicle's nose, its width lies along the right wing. A pinhole model: the half
angles of the field of view are ``atan(sensor_size / (2 focal_length))`` (the pinhole camera
model behind MAVLink's CAMERA_INFORMATION ``focal_length``, ``sensor_size_h``,
``sensor_size_v``). A point is in the image when it lies in front of the lens (below it for a
level vehicle) and inside both half angles; the footprint is where the four corner rays meet
the ground plane. Attitude is the vehicle's roll, pitch and yaw (ZYX Euler angles, body FRD to
NED), so a tilted vehicle looks sideways, as a hard-mounted survey camera does.

Frames: positions are ``(north, east, alt)`` metres above home (the scenario frame of
:mod:`sim.world`; the ground is ``alt = 0``, the stub's world is flat).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class Lens:
    """A camera's optics as CAMERA_INFORMATION describes them (MAVLink common.xml). The
    defaults are a 1/2.3 inch sensor behind a 4.5 mm lens (about 69 x 54 degrees), a common
    survey drone camera."""

    focal_length_mm: float = 4.5
    sensor_h_mm: float = 6.17  # horizontal: along the image width (the vehicle's right)
    sensor_v_mm: float = 4.55  # vertical: along the image height (the vehicle's nose)
    resolution_h_px: int = 4000
    resolution_v_px: int = 3000

    def __post_init__(self) -> None:
        for name in ("focal_length_mm", "sensor_h_mm", "sensor_v_mm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")

    @property
    def half_fov_h_rad(self) -> float:
        return math.atan(self.sensor_h_mm / (2.0 * self.focal_length_mm))

    @property
    def half_fov_v_rad(self) -> float:
        return math.atan(self.sensor_v_mm / (2.0 * self.focal_length_mm))


def body_to_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    """The rotation matrix body FRD -> NED of ZYX Euler angles."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array(
        [
            [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
            [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
            [-sp, sr * cp, cr * cp],
        ]
    )


def quaternion(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, ...]:
    """(w, x, y, z) of the same rotation (MAVLink's quaternion order, 1 0 0 0 = level north)."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def _to_body(rel_neu: FloatArray, roll: float, pitch: float, yaw: float) -> FloatArray:
    """(P, 3) offsets north/east/up -> body FRD."""
    rel_ned = np.column_stack([rel_neu[:, 0], rel_neu[:, 1], -rel_neu[:, 2]])
    return np.asarray(rel_ned @ body_to_ned(roll, pitch, yaw))  # R^T applied row-wise


def covered(
    camera_neu_m: FloatArray,
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    points_neu_m: FloatArray,
    lens: Lens,
) -> BoolArray:
    """(P,) which points (P, 3) one image shows: in front of the lens and inside the field of
    view (on the image border counts)."""
    pts = np.asarray(points_neu_m, dtype=float).reshape(-1, 3)
    if not len(pts):
        return np.zeros(0, dtype=bool)
    body = _to_body(pts - np.asarray(camera_neu_m, dtype=float)[None], roll_rad, pitch_rad, yaw_rad)
    depth = body[:, 2]  # along the optical axis (body down)
    ok = depth > 1e-6
    tan_h, tan_v = math.tan(lens.half_fov_h_rad), math.tan(lens.half_fov_v_rad)
    ok &= np.abs(body[:, 1]) <= depth * tan_h + 1e-9  # across: right wing
    ok &= np.abs(body[:, 0]) <= depth * tan_v + 1e-9  # along: nose
    return np.asarray(ok)


def ground_footprint(
    camera_neu_m: FloatArray, roll_rad: float, pitch_rad: float, yaw_rad: float, lens: Lens
) -> FloatArray | None:
    """(4, 2) north/east metres where the image corners meet the ground (front-left,
    front-right, rear-right, rear-left), or None when the camera is on or below the ground or
    a corner ray misses it (the horizon is in the image)."""
    cam = np.asarray(camera_neu_m, dtype=float)
    height = float(cam[2])
    if not height > 0:
        return None
    tan_h, tan_v = math.tan(lens.half_fov_h_rad), math.tan(lens.half_fov_v_rad)
    rays_body = np.array(
        [[tan_v, -tan_h, 1.0], [tan_v, tan_h, 1.0], [-tan_v, tan_h, 1.0], [-tan_v, -tan_h, 1.0]]
    )
    rays_ned = rays_body @ body_to_ned(roll_rad, pitch_rad, yaw_rad).T
    down = rays_ned[:, 2]
    if (down <= 1e-6).any():
        return None
    t = height / down
    return np.column_stack([cam[0] + t * rays_ned[:, 0], cam[1] + t * rays_ned[:, 1]])


def footprint_size_m(height_m: float, lens: Lens) -> tuple[float, float]:
    """(width, length) metres of a level image taken ``height_m`` above flat ground."""
    return (
        2.0 * height_m * math.tan(lens.half_fov_h_rad),
        2.0 * height_m * math.tan(lens.half_fov_v_rad),
    )
