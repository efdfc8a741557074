"""Generate the stub's parameter tables (``sim/params/*.tsv``) from the autopilots' sources.

Usage::

    python -m tools.gen_param_tables --px4 PX4_CHECKOUT --ardupilot ARDUPILOT_CHECKOUT

Each checkout is a source tree of the firmware (PX4-Autopilot at v1.14, ArduPilot at
Copter-4.5). The facts are read from each project's own parameter metadata, the text its
documentation generators read:

- PX4 (``Tools/px4params``): the ``/** ... */`` comment before each
  ``PARAM_DEFINE_INT32/FLOAT(NAME, default)`` in ``*_params.c``/``params.c`` (``@min``,
  ``@max``, ``@unit``, ``@value``, ``@boolean``), and the ``parameters:`` section of the
  ``module.yaml`` files (``type``, ``default``, ``min``, ``max``, ``unit``, ``values``,
  ``num_instances``/``instance_start`` for ``${i}``).
- ArduPilot (``Tools/autotest/param_metadata/param_parse.py``): the ``// @Param:`` blocks
  (``@Units``, ``@Range``, ``@Values``) of ``ArduCopter/Parameters.cpp`` and of the library
  files its ``@Group``/``@Path`` lines name, recursively, with the group prefixes; the default
  is the last argument of the ``AP_GROUPINFO``/``GSCALAR`` that follows the block (``#define``
  names resolved from the library's and ArduCopter's headers), the type the ``AP_Int8``/
  ``AP_Int16``/``AP_Int32``/``AP_Float`` declaration of its variable.

The published range is ``@min``/``@max`` (PX4) or ``@Range`` (ArduPilot); where only an
enumeration is published (``@value``/``@Values``, PX4 ``@boolean``) the range is its smallest
to its largest value. Bitmasks get no range (the firmware metadata gives none).

Which parameters: those matching :data:`PX4_SELECT` / :data:`COPTER_SELECT`, the groups that
the stub's flight behaviour, the MAVSDK plugins and a ground station's setup pages use (see
docs/sim.md, "Parameter ranges"). A parameter whose default cannot be resolved to a number is
left out (the generator says how many).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

from tools.param_ardupilot import copter_rows
from tools.param_meta import Row
from tools.param_px4 import px4_rows

# -- selection --------------------------------------------------------------------------------

# PX4: multicopter position/attitude/rate control, missions, RTL, takeoff/land, failsafes and
# arming (commander), geofence, follow-me, RC and flight modes, battery, logging, camera
# trigger/capture, MAVLink identity, system, land detector, sensor setup, failure injection.
PX4_SELECT = (
    r"MPC_.*",
    r"MC_(ROLL|PITCH|YAW|ROLLRATE|PITCHRATE|YAWRATE)_.*",
    r"MC_(AIRMODE|YAWRATE_MAX|ROLLRATE_MAX|PITCHRATE_MAX|ACRO_.*)",
    r"MIS_.*",
    r"NAV_(ACC_RAD|MC_ALT_RAD|DLL_ACT|RCL_ACT|LOITER_RAD|TRAFF_AVOID|FORCE_VT|MIN_LTR_ALT)",
    r"RTL_.*",
    r"COM_.*",
    r"GF_.*",
    r"FLW_TGT_.*",
    r"RC_MAP_.*",
    r"RC_(CHAN_CNT|FAILS_THR|RSSI_PWM_MAX|RSSI_PWM_MIN)",
    r"RC([1-8])_(MIN|MAX|TRIM|REV|DZ)",
    r"BAT1_.*",
    r"BAT_(LOW_THR|CRIT_THR|EMERGEN_THR|AVRG_CURRENT)",
    r"SDLOG_.*",
    r"TRIG_.*",
    r"CAM_CAP_.*",
    r"MAV_(SYS_ID|COMP_ID|TYPE|PROTO_VER|FWDEXTSP|HB_FORW_EN|USEHILGPS|RADIO_TOUT)",
    r"SYS_(AUTOSTART|AUTOCONFIG|FAILURE_EN|HAS_MAG|HAS_BARO|HAS_GPS|HAS_NUM_DIST|MC_EST_GROUP)",
    r"LNDMC_.*",
    r"SENS_(BOARD_ROT|BOARD_X_OFF|BOARD_Y_OFF|BOARD_Z_OFF|DPRES_OFF|EN_GPSSIM|EN_BAROSIM)",
    r"SENS_(EN_MAGSIM|IMU_MODE|MAG_MODE|BARO_QNH)",
    r"CAL_(ACC|GYRO|MAG|BARO)0_(ID|PRIO|ROT)",
    r"EKF2_(AID_MASK|HGT_REF|GPS_CTRL|GPS_CHECK|EV_CTRL|MAG_TYPE|REQ_EPH|REQ_EPV)",
    r"CBRK_(SUPPLY_CHK|USB_CHK|IO_SAFETY|FLIGHTTERM|VELPOSERR)",
    r"FD_(FAIL_P|FAIL_R|FAIL_P_TTRI|FAIL_R_TTRI|ESCS_EN|EXT_ATS_EN|IMB_PROP_THR)",
    r"THR_MDL_FAC",
    r"CA_(AIRFRAME|ROTOR_COUNT)",
)

# ArduCopter: the flight code's own parameters (Parameters.cpp), and the groups for arming,
# battery 1, waypoint/loiter/circle navigation, attitude/position control, RTL and landing,
# fence, rally, RC channels 1-8 and RCMAP, servo functions 1-8, flight modes, failsafes,
# camera 1 and mount 1, logging, motors, GCS stream rates of the first two links, mission,
# GPS 1, compass 1, EKF3 sources, board safety, and the SITL parameters the stub simulates.
COPTER_SELECT = (
    r"(FORMAT_VERSION|SYSID_THISMAV|SYSID_MYGCS|PILOT_.*|TELEM_DELAY|RTL_.*|FS_.*)",
    r"(FLTMODE.*|SIMPLE|SUPER_SIMPLE|WP_YAW_BEHAVIOR|LAND_.*|DISARM_DELAY|ANGLE_MAX)",
    r"(FRAME_CLASS|FRAME_TYPE|THROW_.*|GUID_.*|ACRO_.*|RC_SPEED|TKOFF_.*|ESC_CALIBRATION)",
    r"(DEV_OPTIONS|FLIGHT_OPTIONS|TUNE|TUNE_MIN|TUNE_MAX|CH[0-9]+_OPT|THR_DZ|PHLD_BRAKE_.*)",
    r"ARMING_.*",
    r"BATT_.*",
    r"WPNAV_.*",
    r"LOIT_.*",
    r"CIRCLE_.*",
    r"ATC_.*",
    r"PSC_.*",
    r"FENCE_.*",
    r"RALLY_.*",
    r"RC([1-8])_(MIN|MAX|TRIM|REVERSED|DZ|OPTION)",
    r"RC_(OVERRIDE_TIME|OPTIONS|FS_TIMEOUT)",
    r"RCMAP_.*",
    r"SERVO([1-8])_(FUNCTION|MIN|MAX|TRIM|REVERSED)",
    r"CAM1_.*",
    r"MNT1_.*",
    r"LOG_.*",
    r"MOT_.*",
    r"SR[01]_.*",
    r"MIS_.*",
    r"GPS_(TYPE|AUTO_SWITCH|MIN_DGPS|SBAS_MODE|MIN_ELEV|NAVFILTER|GNSS_MODE|RATE_MS|AUTO_CONFIG)",
    r"COMPASS_(ENABLE|USE|AUTODEC|LEARN|ORIENT|EXTERNAL|OFS_X|OFS_Y|OFS_Z|DEC|AUTO_ROT)",
    r"EK3_SRC1_.*",
    r"EK3_(ENABLE|IMU_MASK|PRIMARY)",
    r"AHRS_(EKF_TYPE|ORIENTATION|GPS_USE)",
    r"BRD_(SAFETY_DEFLT|SAFETYOPTION|SAFETY_MASK)",
    r"INS_(GYRO_FILTER|ACCEL_FILTER|FAST_SAMPLE|USE|USE2|USE3)",
    r"SIM_(GPS_DISABLE|BATT_VOLTAGE|ENGINE_FAIL|ENGINE_MUL)",
)


def selected(name: str, patterns: tuple[str, ...]) -> bool:
    return any(re.fullmatch(p, name) for p in patterns)


# -- output -----------------------------------------------------------------------------------


def _fmt(x: float | None) -> str:
    if x is None:
        return ""
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(float(x))


def render(rows: list[Row], header: list[str]) -> str:
    lines = [f"# {h}" for h in header]
    lines.append("# name\ttype\tdefault\tmin\tmax\tunit")
    for r in sorted(rows, key=lambda r: r.name):
        lines.append("\t".join((r.name, r.type, _fmt(r.default), _fmt(r.min), _fmt(r.max), r.unit)))
    return "\n".join(lines) + "\n"


def revision(checkout: Path) -> str:
    """The checkout's git commit when it is a git work tree ("unknown" otherwise)."""
    try:
        out = subprocess.run(
            ["git", "-C", str(checkout), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        )
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return out.stdout.strip()


def iter_selected(rows: Iterator[Row], patterns: tuple[str, ...]) -> list[Row]:
    seen: dict[str, Row] = {}
    for r in rows:
        if len(r.name) <= 16 and selected(r.name, patterns) and r.name not in seen:
            seen[r.name] = r
    return list(seen.values())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--px4", type=Path, help="PX4-Autopilot source tree (v1.14)")
    ap.add_argument("--px4-rev", default="", help="revision to record (default: git HEAD)")
    ap.add_argument("--ardupilot", type=Path, help="ArduPilot source tree (Copter-4.5)")
    ap.add_argument("--ardupilot-rev", default="", help="revision to record")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent.parent / "sim" / "params")
    args = ap.parse_args(argv)
    if args.px4:
        skipped: list[str] = []
        rows = iter_selected(px4_rows(args.px4, skipped), PX4_SELECT)
        rev = args.px4_rev or revision(args.px4)
        head = [
            "PX4 v1.14 parameters: generated by tools/gen_param_tables.py, do not edit",
            f"source: PX4-Autopilot {rev} (*_params.c PARAM_DEFINE comments, module.yaml)",
        ]
        (args.out / "px4_v1_14.tsv").write_text(render(rows, head))
        left = sorted({s for s in skipped if selected(s.split(" ")[0], PX4_SELECT)})
        print(f"px4: {len(rows)} parameters ({len(left)} selected ones left out)")
        for s in left:
            print("  unresolved:", s, file=sys.stderr)
    if args.ardupilot:
        skipped = []
        rows = iter_selected(copter_rows(args.ardupilot, skipped), COPTER_SELECT)
        rev = args.ardupilot_rev or revision(args.ardupilot)
        head = [
            "ArduCopter 4.5 parameters: generated by tools/gen_param_tables.py, do not edit",
            f"source: ArduPilot {rev} (@Param metadata, AP_GROUPINFO/GSCALAR defaults)",
        ]
        (args.out / "copter_4_5.tsv").write_text(render(rows, head))
        left = sorted({s for s in skipped if selected(s.split(" ")[0], COPTER_SELECT)})
        print(f"ardupilot: {len(rows)} parameters ({len(left)} selected ones left out)")
        for s in left:
            print("  unresolved:", s, file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
