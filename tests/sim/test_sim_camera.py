"""The camera component (``sim/camera.py``, component 100) and its footprint geometry
(``sim/footprint.py``): MAVLink camera protocol v2 requests and captures in-process, component
targeting, bad parameters, missions that photograph every PoI on both personalities (checked
from the captures), pymavlink asking for CAMERA_INFORMATION over UDP, and MAVSDK's camera
plugin (camera list, take_photo, start_photo_interval, capture_info) once per personality."""

from __future__ import annotations

import asyncio
import itertools
import math
import time
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from pymavlink import mavutil

from mavswarm.mavlink.codec import Codec
from mavswarm.mavlink.dialect import mavlink as mav
from mavswarm.mavlink.mission import MissionItem
from mavswarm.scenario import parse_scenario
from sim import footprint as fp
from sim import fuzz as fz
from sim.camera import CAMERA_COMPONENT_ID, MISSION_ITEMS
from sim.cli import build_parser, make_swarm
from sim.gps import GpsNoiseConfig
from sim.log import read_log
from sim.swarm import Swarm, SwarmConfig, config_from_scenario, specs_for
from tests.sim.sim_helpers import running_sim, wait_until
from tests.sim.test_sim_faults import run_s, stamp

CAM = CAMERA_COMPONENT_ID
LENS = fp.Lens()


def camera_swarm(autopilot: str = "px4", **kw: Any) -> Swarm:
    return Swarm(SwarmConfig(vehicles=specs_for(1, autopilot), camera=True, **kw))


def send(sw: Swarm, msg: Any) -> tuple[list[Any], list[Any]]:
    """Hand ``msg`` to vehicle 1; what (autopilot, camera) sent back."""
    sw.drain(0)
    sw.drain_camera(0)
    sw.handle(0, stamp(msg))
    return sw.drain(0), sw.drain_camera(0)


def command(
    sw: Swarm, cmd: int, *params: float, target: int = CAM
) -> tuple[list[int], list[int], list[Any]]:
    """A COMMAND_LONG to component ``target``: (autopilot acks, camera acks, camera output)."""
    p = [*params, *([0.0] * (7 - len(params)))]
    ap, cam = send(sw, mav.MAVLink_command_long_message(1, target, cmd, 0, *p))

    def acks(msgs: list[Any]) -> list[int]:
        return [int(m.result) for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == cmd]

    return acks(ap), acks(cam), cam


def kinds(msgs: list[Any]) -> list[str]:
    return [m.get_type() for m in msgs]


# -- geometry ----------------------------------------------------------------------------------


def test_footprint_of_a_level_and_a_tilted_image() -> None:
    w, h = fp.footprint_size_m(20.0, LENS)
    assert w == pytest.approx(2 * 20 * 6.17 / 9.0)  # 27.4 m across, 20.2 m along
    assert h == pytest.approx(2 * 20 * 4.55 / 9.0)
    cam = np.array([0.0, 0.0, 20.0])
    corners = fp.ground_footprint(cam, 0.0, 0.0, 0.0, LENS)
    assert corners is not None
    np.testing.assert_allclose(np.abs(corners), [[h / 2, w / 2]] * 4, atol=1e-9)
    # heading east: the image width now lies north-south
    east = fp.ground_footprint(cam, 0.0, 0.0, math.pi / 2, LENS)
    assert east is not None
    np.testing.assert_allclose(np.abs(east), [[w / 2, h / 2]] * 4, atol=1e-9)
    pts = np.array(
        [
            [h / 2 - 0.1, w / 2 - 0.1, 0.0],  # inside the corner
            [h / 2 + 0.1, 0.0, 0.0],  # just ahead of the image
            [0.0, w / 2 + 0.1, 0.0],  # just right of it
            [0.0, 0.0, 25.0],  # above the camera
            [0.0, 0.0, 10.0],  # a raised PoI below it
        ]
    )
    assert fp.covered(cam, 0.0, 0.0, 0.0, pts, LENS).tolist() == [True, False, False, False, True]
    # 10 degrees nose down (pitch -10, accelerating forward): the hard-mounted camera looks
    # back, the image moves behind by about 20 tan(10) = 3.5 m
    tilted = fp.ground_footprint(cam, 0.0, math.radians(-10.0), 0.0, LENS)
    assert tilted is not None
    assert tilted[:, 0].mean() < -3.0
    behind = np.array([[-h / 2 - 0.1, 0.0, 0.0]])
    assert fp.covered(cam, 0.0, 0.0, 0.0, behind, LENS).tolist() == [False]
    assert fp.covered(cam, 0.0, math.radians(-10), 0.0, behind, LENS).tolist() == [True]
    # the horizon in the image: no ground footprint; no camera below ground
    assert fp.ground_footprint(cam, 0.0, math.radians(-70.0), 0.0, LENS) is None
    assert fp.ground_footprint(np.array([0.0, 0.0, 0.0]), 0.0, 0.0, 0.0, LENS) is None
    w_, x, y, z = fp.quaternion(0.0, 0.0, math.pi / 2)
    assert (w_, x, y, z) == pytest.approx((math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)))


def test_the_camera_is_opt_in() -> None:
    """Off by default (as in ArduPilot and PX4 SITL); --camera or the scenario's camera
    parameter puts one on every vehicle."""
    assert make_swarm(build_parser().parse_args(["--vehicles", "2"])).cameras == []
    sw = make_swarm(build_parser().parse_args(["--vehicles", "2", "--camera"]))
    assert [c.system_id for c in sw.cameras] == [1, 2]
    assert "images" not in Swarm(SwarmConfig(vehicles=specs_for(1))).summary()
    assert survey_swarm("px4").cameras[0].pois_neu_m.shape == (len(POIS) + 1, 3)


# -- the component in-process --------------------------------------------------------------------


def test_heartbeat_information_and_the_requests_mavsdk_sends() -> None:
    sw = camera_swarm("ardupilot")
    run_s(sw, 3.0)
    beats = [m for m in sw.drain_camera(0) if m.get_type() == "HEARTBEAT"]
    assert len(beats) == 3  # 1 Hz
    assert (beats[0].type, beats[0].autopilot) == (mav.MAV_TYPE_CAMERA, mav.MAV_AUTOPILOT_INVALID)
    # REQUEST_MESSAGE: the ack, then the message
    expected = {
        mav.MAVLINK_MSG_ID_CAMERA_INFORMATION: "CAMERA_INFORMATION",
        mav.MAVLINK_MSG_ID_CAMERA_SETTINGS: "CAMERA_SETTINGS",
        mav.MAVLINK_MSG_ID_STORAGE_INFORMATION: "STORAGE_INFORMATION",
        mav.MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS: "CAMERA_CAPTURE_STATUS",
    }
    for msgid, name in expected.items():
        ap_acks, cam_acks, out = command(sw, mav.MAV_CMD_REQUEST_MESSAGE, msgid)
        assert (ap_acks, cam_acks, kinds(out)) == ([], [0], ["COMMAND_ACK", name])
    info = command(sw, mav.MAV_CMD_REQUEST_MESSAGE, 259)[2][1]
    assert bytes(info.vendor_name).rstrip(b"\0") == b"mavswarm"
    assert (info.focal_length, info.resolution_h, info.resolution_v) == (4.5, 4000, 3000)
    assert info.sensor_size_h == pytest.approx(6.17)
    assert info.flags == mav.CAMERA_CAP_FLAGS_CAPTURE_IMAGE
    assert info.cam_definition_uri == ""
    # the deprecated commands MAVSDK sends on every second retry
    legacy = {
        mav.MAV_CMD_REQUEST_CAMERA_INFORMATION: ((1,), "CAMERA_INFORMATION"),
        mav.MAV_CMD_REQUEST_CAMERA_SETTINGS: ((1,), "CAMERA_SETTINGS"),
        mav.MAV_CMD_REQUEST_STORAGE_INFORMATION: ((0, 1), "STORAGE_INFORMATION"),
        mav.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS: ((1,), "CAMERA_CAPTURE_STATUS"),
    }
    for cmd, (params, name) in legacy.items():
        assert kinds(command(sw, cmd, *params)[2]) == ["COMMAND_ACK", name]
    # no video: its messages are unsupported
    video = mav.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION
    assert command(sw, mav.MAV_CMD_REQUEST_MESSAGE, video)[1] == [mav.MAV_RESULT_UNSUPPORTED]
    assert command(sw, mav.MAV_CMD_VIDEO_START_CAPTURE)[1] == [mav.MAV_RESULT_UNSUPPORTED]
    assert sw.fault_counts == {}


def test_commands_for_component_1_are_the_autopilots_for_100_the_cameras() -> None:
    sw = camera_swarm("px4")
    start = mav.MAV_CMD_IMAGE_START_CAPTURE
    # to the autopilot: it does not know the command, the camera stays silent
    assert command(sw, start, 0, 0, 1, target=1)[:2] == ([mav.MAV_RESULT_UNSUPPORTED], [])
    assert sw.cameras[0].captures == []
    # to the camera: taken, the autopilot stays silent
    ap_acks, cam_acks, out = command(sw, start, 0, 0, 1)
    assert (ap_acks, cam_acks) == ([], [0])
    assert kinds(out) == ["COMMAND_ACK", "CAMERA_IMAGE_CAPTURED", "CAMERA_TRIGGER"]
    # arming addressed to the camera: UNSUPPORTED from the camera, the vehicle stays disarmed
    arm = mav.MAV_CMD_COMPONENT_ARM_DISARM
    assert command(sw, arm, 1)[:2] == ([], [mav.MAV_RESULT_UNSUPPORTED])
    assert not sw.vehicles[0].armed
    # broadcast (component 0): arming is the autopilot's alone, a capture the camera's
    assert command(sw, arm, 1, target=0)[:2] == ([0], [])
    assert sw.vehicles[0].armed
    ap_acks, cam_acks, _ = command(sw, start, 0, 0, 1, target=0)
    assert cam_acks == [0]
    version = mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    assert command(sw, mav.MAV_CMD_REQUEST_MESSAGE, version, target=0)[:2] == ([0], [])
    info = mav.MAVLINK_MSG_ID_CAMERA_INFORMATION
    assert command(sw, mav.MAV_CMD_REQUEST_MESSAGE, info, target=0)[1] == [0]
    assert len(sw.cameras[0].captures) == 2
    # another system's camera: nothing
    _, cam = send(sw, mav.MAVLink_command_long_message(2, CAM, start, 0, 0, 0, 1, 0, 0, 0, 0))
    assert cam == []
    assert len(sw.cameras[0].captures) == 2


def test_arducopters_autopilot_passes_camera_commands_on_to_its_camera() -> None:
    """ArduPilot's AP_Camera: a camera command to component 1 drives the camera (the ACK is
    the autopilot's); PX4 leaves them to the camera component; without a camera, or as a
    broadcast the camera answers itself, the autopilot takes none."""
    sw = camera_swarm("ardupilot")
    start, digicam = mav.MAV_CMD_IMAGE_START_CAPTURE, mav.MAV_CMD_DO_DIGICAM_CONTROL
    ap_acks, cam_acks, out = command(sw, start, 0, 0, 1, target=1)
    assert (ap_acks, cam_acks) == ([mav.MAV_RESULT_ACCEPTED], [])
    assert "CAMERA_IMAGE_CAPTURED" in kinds(out)  # the camera took it, as component 100
    assert command(sw, digicam, 0, 0, 0, 0, 1, target=1)[:2] == ([mav.MAV_RESULT_ACCEPTED], [])
    assert len(sw.cameras[0].captures) == 2
    trigg = mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST
    assert command(sw, trigg, math.nan, target=1)[0] == [mav.MAV_RESULT_DENIED]  # the camera's
    ap_acks, cam_acks, _ = command(sw, start, 0, 0, 1, target=0)  # broadcast: once, the camera
    assert (ap_acks, cam_acks) == ([mav.MAV_RESULT_UNSUPPORTED], [mav.MAV_RESULT_ACCEPTED])
    assert len(sw.cameras[0].captures) == 3
    plain = Swarm(SwarmConfig(vehicles=specs_for(1, "ardupilot")))  # no camera on board
    assert command(plain, start, 0, 0, 1, target=1)[0] == [mav.MAV_RESULT_UNSUPPORTED]
    px4 = camera_swarm("px4")
    assert command(px4, start, 0, 0, 1, target=1)[0] == [mav.MAV_RESULT_UNSUPPORTED]


def test_single_shots_intervals_and_the_geotag_of_the_true_pose() -> None:
    sw = camera_swarm("px4", gps=GpsNoiseConfig(sigma_m=3.0), seed=3)
    v = sw.vehicles[0]
    assert v.arm() == 0
    assert v.takeoff(math.nan) == 0
    run_s(sw, 8.0)
    truth = sw.state.pos_ned_m[0].copy()
    start = mav.MAV_CMD_IMAGE_START_CAPTURE
    out = command(sw, start, 0, 0, 1, 1)[2]
    img = next(m for m in out if m.get_type() == "CAMERA_IMAGE_CAPTURED")
    lat, lon, alt = sw.geo.to_geodetic(truth[None])
    assert img.lat == pytest.approx(lat[0] * 1e7, abs=2)  # the truth (within 2e-7 deg)
    assert img.lon == pytest.approx(lon[0] * 1e7, abs=2)
    assert img.alt == pytest.approx(alt[0] * 1000, abs=20)
    true_rel_alt = float(v.home_ned[2] - truth[2])
    assert img.relative_alt == pytest.approx(true_rel_alt * 1000, abs=2)
    # the GPS error is not in the geotag: the vehicle believes it is elsewhere
    reported = sw.state.pos_ned_m[0] + sw.gps_err_m[0]
    assert np.hypot(*(reported - truth)[:2]) > 0.5
    assert abs(v.alt_rel_m - true_rel_alt) > 0.3
    assert (img.image_index, img.capture_result, img.file_url) == (
        0,
        1,
        "file:///DCIM/001/IMG_00000.JPG",
    )
    assert np.linalg.norm(img.q) == pytest.approx(1.0, abs=1e-6)
    # the same sequence number again (a retransmission): not a second image
    assert command(sw, start, 0, 0, 1, 1)[1] == [0]
    assert len(sw.cameras[0].captures) == 1
    # three images one second apart, the first at once
    assert command(sw, start, 0, 1.0, 3)[1] == [0]
    run_s(sw, 5.0)
    caps = sw.cameras[0].captures
    assert [c.index for c in caps] == [0, 1, 2, 3]
    assert np.diff([c.t_s for c in caps[1:]]) == pytest.approx([1.0, 1.0], abs=0.06)
    # until stopped: capture status shows the interval, stop ends it
    assert command(sw, start, 0, 2.0, 0)[1] == [0]
    status = command(sw, mav.MAV_CMD_REQUEST_MESSAGE, 262)[2][1]
    assert (status.image_status, status.image_interval, status.image_count) == (2, 2.0, 5)
    run_s(sw, 4.1)
    assert command(sw, mav.MAV_CMD_IMAGE_STOP_CAPTURE)[1] == [0]
    n = len(caps)
    assert n == 7
    run_s(sw, 5.0)
    assert len(caps) == n
    # a missed image re-requested by index (MAVSDK's request_missing_capture_info)
    again = command(sw, mav.MAV_CMD_REQUEST_MESSAGE, 263, 2)[2]
    assert kinds(again) == ["COMMAND_ACK", "CAMERA_IMAGE_CAPTURED"]
    assert again[1].image_index == 2
    assert command(sw, mav.MAV_CMD_REQUEST_CAMERA_IMAGE_CAPTURE, 3)[2][1].image_index == 3
    trig = [m for m in command(sw, start, 0, 0, 1)[2] if m.get_type() == "CAMERA_TRIGGER"]
    assert trig[0].seq == n


BAD_LONG: list[tuple[int, tuple[float, ...]]] = [
    (mav.MAV_CMD_IMAGE_START_CAPTURE, (0, math.nan, 5)),  # interval NaN
    (mav.MAV_CMD_IMAGE_START_CAPTURE, (0, 0.01, 5)),  # faster than the camera
    (mav.MAV_CMD_IMAGE_START_CAPTURE, (0, math.inf, 0)),
    (mav.MAV_CMD_IMAGE_START_CAPTURE, (0, 1, -1)),  # count < 0
    (mav.MAV_CMD_IMAGE_START_CAPTURE, (0, 1, 2.5)),  # not a count
    (mav.MAV_CMD_IMAGE_START_CAPTURE, (0, 1, 1e30)),
    (mav.MAV_CMD_IMAGE_START_CAPTURE, (0, 1, math.nan)),
    (mav.MAV_CMD_IMAGE_START_CAPTURE, (7, 0, 1)),  # another camera
    (mav.MAV_CMD_REQUEST_MESSAGE, (math.nan,)),
    (mav.MAV_CMD_REQUEST_MESSAGE, (259.5,)),
    (mav.MAV_CMD_REQUEST_MESSAGE, (263, 99)),  # no such image
    (mav.MAV_CMD_REQUEST_MESSAGE, (263, -math.inf)),
    (mav.MAV_CMD_REQUEST_MESSAGE, (261, 7)),  # no such storage
    (mav.MAV_CMD_REQUEST_CAMERA_INFORMATION, (2,)),  # neither 0 nor 1
    (mav.MAV_CMD_REQUEST_CAMERA_IMAGE_CAPTURE, (math.nan,)),
    (mav.MAV_CMD_SET_CAMERA_MODE, (0, mav.CAMERA_MODE_VIDEO)),  # no video
]


def test_bad_parameters_are_refused_and_contained() -> None:
    sw = camera_swarm("ardupilot")
    for cmd, params in BAD_LONG:
        assert command(sw, cmd, *params)[1] == [mav.MAV_RESULT_DENIED], (cmd, params)
    # extreme values through COMMAND_INT too
    for x in (-(2**31), 2**31 - 1):
        _, cam = send(
            sw,
            mav.MAVLink_command_int_message(
                1, CAM, 0, mav.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 0, 3.4e38, -3.4e38, 0, x, x, 0
            ),
        )
        assert [m.result for m in cam if m.get_type() == "COMMAND_ACK"] == [mav.MAV_RESULT_DENIED]
    # camera mission items with bad values change nothing
    camera = sw.cameras[0]
    denied, accepted = mav.MAV_RESULT_DENIED, mav.MAV_RESULT_ACCEPTED
    for it, result in (
        (MissionItem(command=mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, param1=math.nan), denied),
        (MissionItem(command=mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, param1=-5.0), denied),
        (MissionItem(command=mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, param1=math.inf), denied),
        (MissionItem(command=mav.MAV_CMD_IMAGE_START_CAPTURE, param2=-1.0, param3=0.0), denied),
        (MissionItem(command=mav.MAV_CMD_IMAGE_START_CAPTURE, param3=math.nan), denied),
        (MissionItem(command=mav.MAV_CMD_DO_DIGICAM_CONTROL, x=2**31 - 1), accepted),  # no shot
        (MissionItem(command=mav.MAV_CMD_NAV_WAYPOINT), mav.MAV_RESULT_UNSUPPORTED),
    ):
        assert camera.mission_item(it) == result, it
    assert set(MISSION_ITEMS) == {
        mav.MAV_CMD_IMAGE_START_CAPTURE,
        mav.MAV_CMD_IMAGE_STOP_CAPTURE,
        mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
        mav.MAV_CMD_DO_DIGICAM_CONTROL,
    }
    run_s(sw, 2.0)
    assert camera.captures == []
    assert not camera.failed
    assert sw.fault_counts == {}
    assert command(sw, mav.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1)[1] == [0]  # it still works
    assert len(camera.captures) == 1


def test_a_camera_fault_silences_the_camera_not_the_vehicle() -> None:
    sw = camera_swarm("ardupilot")
    camera = sw.cameras[0]

    def broken() -> Any:
        raise ZeroDivisionError("pose")

    camera.pose = broken
    assert command(sw, mav.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1)[1] == []  # dropped
    assert camera.failed
    assert [k[1] for k in sw.fault_counts] == ["camera handling COMMAND_LONG"]
    v = sw.vehicles[0]
    assert not v.failed
    # the mission hook of a failed camera does nothing; the autopilot goes on
    assert v.mission_do_hook is not None
    v.mission_do_hook(MissionItem(command=mav.MAV_CMD_DO_DIGICAM_CONTROL, x=1))
    run_s(sw, 2.0)
    assert sw.drain_camera(0) == []
    assert any(m.get_type() == "HEARTBEAT" for m in sw.drain(0))
    arm = mav.MAV_CMD_COMPONENT_ARM_DISARM
    assert command(sw, arm, 1, target=1)[:2] == ([0], [])
    assert v.armed


def test_the_fuzzers_datagrams_leave_the_camera_answering() -> None:
    """The fuzzer's vocabulary (sim/fuzz.py, camera commands to component 100 included),
    in-process: no fault, and the camera answers a normal request afterwards."""
    sw = camera_swarm("px4")
    gen = fz.Generator(11, [1])
    codec = Codec(1, 1)
    handled = camera_acks = 0
    for k in range(3000):
        for msg in codec.decode_datagram(gen.datagram(fz.CATEGORIES[k % len(fz.CATEGORIES)])):
            sw.handle(0, msg)
            handled += 1
        camera_acks += kinds(sw.drain_camera(0)).count("COMMAND_ACK")
        if k % 50 == 0:
            run_s(sw, 0.05)
    assert handled > 1000
    assert camera_acks > 10  # the fuzz reached the camera
    assert sw.fault_counts == {}
    assert not sw.cameras[0].failed
    assert not sw.vehicles[0].failed
    out = command(sw, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_CAMERA_INFORMATION)[2]
    assert kinds(out) == ["COMMAND_ACK", "CAMERA_INFORMATION"]


# -- missions that photograph the PoI ------------------------------------------------------------

POIS = [(30.0, 5.0), (70.0, -8.0), (100.0, -20.0), (50.0, -42.0)]
FAR_POI = (-60.0, 60.0)  # no leg passes it


def survey_swarm(autopilot: str) -> Swarm:
    scenario = parse_scenario(
        {
            "dims": 3,
            "area": {"min": [-100, -100, 0], "max": [150, 100, 40]},
            "vehicles": [{"spawn": [0, 0], "autopilot": autopilot}],
            "pois": [{"position": [n, e, 0.0]} for n, e in [*POIS, FAR_POI]],
            "params": {"camera": 1},
        }
    )
    return Swarm(config_from_scenario(scenario, telemetry=False), scenario)


def latlon(sw: Swarm, north: float, east: float) -> tuple[int, int]:
    lat, lon, _ = sw.geo.to_geodetic(np.array([[north, east, 0.0]]))
    return round(lat[0] * 1e7), round(lon[0] * 1e7)


@pytest.mark.parametrize(("autopilot", "trigger"), [("ardupilot", "distance"), ("px4", "interval")])
def test_a_mission_photographs_every_poi(autopilot: str, trigger: str, tmp_path: Any) -> None:
    sw = survey_swarm(autopilot)
    v = sw.vehicles[0]
    alt = 20.0
    frame = mav.MAV_FRAME_MISSION

    def wp(n: float, e: float) -> MissionItem:
        x, y = latlon(sw, n, e)
        return MissionItem(x=x, y=y, z=alt)

    if trigger == "distance":  # a picture every 10 m (the image is 20 m long)
        start = MissionItem(
            command=mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, frame=frame, param1=10.0, param3=1.0
        )
        stop = MissionItem(command=mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, frame=frame, param1=0.0)
    else:  # every 1.5 s (about 7.5 m at 5 m/s)
        start = MissionItem(command=mav.MAV_CMD_IMAGE_START_CAPTURE, frame=frame, param2=1.5)
        stop = MissionItem(command=mav.MAV_CMD_IMAGE_STOP_CAPTURE, frame=frame)
    shot = MissionItem(command=mav.MAV_CMD_DO_DIGICAM_CONTROL, frame=frame, x=1)
    items = [
        MissionItem(command=mav.MAV_CMD_NAV_TAKEOFF, z=alt),
        wp(0.0, 0.0),
        shot,  # one picture over home, before the survey
        start,
        wp(100.0, 0.0),
        wp(100.0, -40.0),
        wp(40.0, -40.0),
        stop,
        MissionItem(command=mav.MAV_CMD_NAV_LAND),  # here
    ]
    if autopilot == "ardupilot":
        items.insert(0, MissionItem())  # item 0: home, never flown
    stop_seq = items.index(stop)
    items = [replace(it, seq=k) for k, it in enumerate(items)]
    node = sw.nodes[0]
    node.mission = type(node.mission)(system_id=1, component_id=1, initial={0: items})
    node.machines = (node.mission, node.commands, node.params)
    v.mission_replaced()
    auto = v.p.mode("AUTO" if autopilot == "ardupilot" else "AUTO.MISSION").custom_mode
    if autopilot == "ardupilot":
        assert v.try_mode(auto) == 0
        assert v.arm() == 0
    else:
        assert v.arm() == 0
        assert v.try_mode(auto) == 0
    t_stop = None
    for _ in range(300):
        run_s(sw, 0.5)
        if t_stop is None and v.mission_seq > stop_seq:
            t_stop = sw.clock.now_s
        if not v.armed and v.mission_finished:
            break
    assert v.mission_finished
    assert not v.armed
    cam = sw.cameras[0]
    caps = cam.captures
    assert t_stop is not None
    assert all(c.t_s <= t_stop + 0.05 for c in caps)  # none after the stop item
    # the DIGICAM shot over home, at survey height
    assert caps[0].pose.rel_alt_m == pytest.approx(alt, abs=1.0)
    assert math.hypot(*caps[0].pose.neu_m[:2]) < 1.5
    # every PoI is in some image, checked from the captures' poses
    pois = sw.scenario.poi_array() if sw.scenario is not None else np.zeros((0, 3))
    seen = np.zeros(len(pois), dtype=bool)
    for c in caps:
        cam_pos = np.array(c.pose.neu_m)
        seen |= fp.covered(cam_pos, c.pose.roll_rad, c.pose.pitch_rad, c.pose.yaw_rad, pois, LENS)
    assert seen.tolist() == [True] * len(POIS) + [False]
    assert sorted(cam.photographed) == list(range(len(POIS)))
    summary = sw.summary()
    assert summary["poi_photographed"] == {1: [0, 1, 2, 3]}
    assert summary["poi_photographed_total"] == 4
    assert summary["images"] == {1: len(caps)}
    spacing = [
        math.dist(a.pose.neu_m[:2], b.pose.neu_m[:2]) for a, b in itertools.pairwise(caps[1:])
    ]
    if trigger == "distance":  # 10 m apart (0.25 m per controller step at 5 m/s)
        assert min(spacing[:5]) >= 10.0
        assert max(spacing[:5]) < 10.6
    # the flight log has every image with its footprint
    path = tmp_path / "cam.npz"
    sw.log.save(path)
    log = read_log(path)
    events = log.events_of("capture", 1)
    assert len(events) == len(caps)
    assert events[0]["value"]["footprint"] is not None
    assert log.summary["poi_photographed"] == {"1": [0, 1, 2, 3]}


# -- real peers over loopback UDP ----------------------------------------------------------------


def _pymavlink_session(gcs_port: int) -> dict[str, Any]:
    """Blocking (run in a thread): the camera's heartbeat, then REQUEST_MESSAGE for
    CAMERA_INFORMATION addressed to component 100."""
    m = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190
    )
    try:
        out: dict[str, Any] = {}
        end = time.monotonic() + 10
        while time.monotonic() < end and "cam_hb" not in out:
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None and hb.get_srcComponent() == CAM:
                out["cam_hb"] = (hb.type, hb.autopilot)
        # pymavlink takes the vehicle's type from the autopilot, not from the camera's
        # heartbeat (MAV_AUTOPILOT_INVALID: mavutil's probably_vehicle_heartbeat)
        out["vehicle_type"] = m.sysid_state[1].mav_type
        m.mav.command_long_send(1, CAM, mav.MAV_CMD_REQUEST_MESSAGE, 0, 259, 0, 0, 0, 0, 0, 0)
        end = time.monotonic() + 10
        while time.monotonic() < end and "info" not in out:
            msg = m.recv_match(
                type=["COMMAND_ACK", "CAMERA_INFORMATION"], blocking=True, timeout=0.5
            )
            if msg is None:
                continue
            if msg.get_type() == "COMMAND_ACK":
                out["ack"] = (msg.get_srcComponent(), msg.command, msg.result)
            else:
                out["info"] = (msg.get_srcComponent(), bytes(msg.model_name).rstrip(b"\0"))
        return out
    finally:
        m.close()


async def test_pymavlink_requests_camera_information() -> None:
    async with running_sim(1, "ardupilot", 5.0, camera=True) as sim:
        out = await asyncio.to_thread(_pymavlink_session, sim.gcs_port)
    assert out["cam_hb"] == (mav.MAV_TYPE_CAMERA, mav.MAV_AUTOPILOT_INVALID)
    assert out["vehicle_type"] == mav.MAV_TYPE_QUADROTOR
    assert out["ack"] == (CAM, mav.MAV_CMD_REQUEST_MESSAGE, 0)
    assert out["info"] == (CAM, b"sim nadir camera")


mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.camera import CameraAsync  # noqa: E402

T = 20.0


async def _first(gen: Any, pred: Any = bool, timeout_s: float = T) -> Any:
    async def take() -> Any:
        async for item in gen:
            if pred(item):
                return item
        return None

    return await asyncio.wait_for(take(), timeout_s)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
async def test_mavsdk_camera_plugin(autopilot: str) -> None:
    gps = GpsNoiseConfig(sigma_m=1.0)
    async with running_sim(1, autopilot, 5.0, camera=True, gps=gps) as sim:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{sim.gcs_port}")
            system = await m.first_autopilot(timeout_s=T)
            camera = CameraAsync(system)
            listed = await _first(camera.subscribe_camera_list(), lambda cl: bool(cl.cameras))
            info = listed.cameras[0]
            assert (info.component_id, info.vendor_name, info.model_name) == (
                CAM,
                "mavswarm",
                "sim nadir camera",
            )
            assert info.focal_length_mm == pytest.approx(4.5)
            captures: list[Any] = []

            async def collect() -> None:
                async for c in camera.subscribe_capture_info():
                    captures.append(c)

            task = asyncio.create_task(collect())
            await asyncio.sleep(0.3)
            await asyncio.wait_for(camera.take_photo(CAM), T)
            await wait_until(lambda: len(captures) >= 1, T, "capture_info of take_photo")
            c0 = captures[0]
            truth = sim.swarm.cameras[0].captures[0].pose
            # the geotag is the true position; the reported one is off by the GPS error
            assert c0.position.latitude_deg == pytest.approx(truth.lat_deg, abs=2e-7)
            assert c0.position.longitude_deg == pytest.approx(truth.lon_deg, abs=2e-7)
            assert c0.position.relative_altitude_m == pytest.approx(truth.rel_alt_m, abs=0.01)
            est = sim.vehicle(1).est_pos
            lat, lon, _ = sim.swarm.geo.to_geodetic(est[None])
            off_m = np.hypot(
                (c0.position.latitude_deg - lat[0]) * 111_320.0,
                (c0.position.longitude_deg - lon[0]) * 111_320.0 * math.cos(math.radians(lat[0])),
            )
            assert off_m < 5.0  # within 5 sigma of the 1 m GPS error
            assert c0.index == 0
            assert c0.is_success
            await asyncio.wait_for(camera.start_photo_interval(CAM, 1.0), T)
            await wait_until(lambda: len(captures) >= 4, T, "three interval captures")
            await asyncio.wait_for(camera.stop_photo_interval(CAM), T)
            n = len(sim.swarm.cameras[0].captures)
            await asyncio.sleep(1.0)  # 5 s of simulated time
            assert len(sim.swarm.cameras[0].captures) == n
            assert [c.index for c in captures] == list(range(len(captures)))
            task.cancel()
