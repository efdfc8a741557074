"""The personalities' parameter tables (issue: SITL gaps, item 8): the generated PX4 v1.14 and
ArduCopter 4.5 tables (``sim/params``), their merge with the hand-written entries, the
generator on small inputs in the firmware's own formats, and the tables over MAVLink
(pymavlink PARAM_SET/PARAM_VALUE, MAVSDK ``param.get_all_params``)."""

from __future__ import annotations

import asyncio
import re
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from mavswarm.mavlink.dialect import mavlink as mav
from sim import personality as pers
from sim.params import COPTER_TABLE, PX4_TABLE, ParamSpec, load_table, merged
from sim.personality import ARDUCOPTER, PERSONALITIES, PX4
from sim.swarm import Swarm, SwarmConfig, specs_for
from tests.sim.sim_helpers import RunningSim, running_sim
from tests.sim.test_sim_faults import stamp
from tools import gen_param_tables as gen

R32, I8, I16, I32 = (
    mav.MAV_PARAM_TYPE_REAL32,
    mav.MAV_PARAM_TYPE_INT8,
    mav.MAV_PARAM_TYPE_INT16,
    mav.MAV_PARAM_TYPE_INT32,
)
TABLES = {"ardupilot": COPTER_TABLE, "px4": PX4_TABLE}
HAND = {"ardupilot": pers._COPTER_PARAMS, "px4": pers._PX4_PARAMS}

# Where a hand entry deliberately differs from the published table, and why.
DIFFERENCES: dict[str, dict[str, str]] = {
    "ardupilot": {
        "BATT_CAPACITY": "default 5000 mAh: the stub's simulated pack (firmware 3300)",
        "BATT_LOW_VOLT": "default 10.5 V: the stub's low-battery failsafe is on (firmware 0)",
        "FRAME_CLASS": "default 1 (quad): SITL's default_params/copter.parm (firmware 0)",
        "SIM_BATT_VOLTAGE": "range 0..60 V: SITL.cpp publishes none; the stub's physics limit",
        "SIM_ENGINE_FAIL": "SITL.cpp has no @Param block for it (not in the metadata)",
        "SIM_ENGINE_MUL": "SITL.cpp has no @Param block for it (not in the metadata)",
        "SIM_RC_FAIL": "ArduPilot SITL's own (SITL.cpp), not in the flight code's metadata",
        "RC_OVERRIDE_TIME": "range -1..120 s: the published 0..120 omits the documented -1, never",
        "PILOT_Y_RATE": "not in the generated table; the Copter 4.5 reference: 202.5 deg/s, 1..360",
        **{
            name: "AP_Follow's FOLL_ group is not among the generator's selected groups; values "
            "from AP_Follow.cpp (Copter 4.5)"
            for name in (
                "FOLL_ENABLE",
                "FOLL_SYSID",
                "FOLL_DIST_MAX",
                "FOLL_OFS_TYPE",
                "FOLL_OFS_X",
                "FOLL_OFS_Y",
                "FOLL_OFS_Z",
                "FOLL_YAW_BEHAVE",
                "FOLL_POS_P",
                "FOLL_ALT_TYPE",
            )
        },
    },
    "px4": {
        "NAV_ACC_RAD": "default 2 m: rc.mc_defaults sets it for multicopters (firmware 10)",
        "SYS_AUTOSTART": "default 10015: the SITL airframe (firmware 0)",
        "BAT1_CAPACITY": "default 5000 mAh: the stub's simulated pack (firmware -1, unknown)",
        "COM_RC_IN_MODE": "default 1 (joystick only): PX4 SITL's start-up setting (firmware 3)",
    },
}


def test_tables_are_a_few_hundred_unique_short_names() -> None:
    for autopilot, table in TABLES.items():
        specs = load_table(table)
        names = [p.name for p in specs]
        assert 300 <= len(specs) <= 600, (autopilot, len(specs))
        assert len(set(names)) == len(names)
        assert all(re.fullmatch(r"[A-Z][A-Z0-9_]{0,15}", n) for n in names), autopilot
        allowed = {R32, I32} if autopilot == "px4" else {R32, I8, I16, I32}
        assert {p.type for p in specs} == allowed
        # the personality serves all of it, each name once
        served = [p.name for p in PERSONALITIES[autopilot].params]
        assert len(set(served)) == len(served)
        assert set(names) <= set(served)


def test_published_defaults_are_inside_their_ranges_but_for_a_few_not_set_values() -> None:
    outside = {
        (autopilot, p.name)
        for autopilot, table in TABLES.items()
        for p in load_table(table)
        if (p.min is not None and p.value < p.min) or (p.max is not None and p.value > p.max)
    }
    # the firmware's own metadata: 0 means "not set" for these
    assert outside == {
        ("px4", "BAT1_N_CELLS"),
        ("ardupilot", "FENCE_TOTAL"),
        ("ardupilot", "MOT_BAT_VOLT_MAX"),
        ("ardupilot", "MOT_BAT_VOLT_MIN"),
    }
    for autopilot in TABLES:
        for p in PERSONALITIES[autopilot].params:
            assert p.problem(p.value) is None, p  # writing the defaults back is never refused


def test_every_hand_entry_agrees_with_the_published_table_or_says_why() -> None:
    for autopilot, table in TABLES.items():
        published = {p.name: p for p in load_table(table)}
        differing = set()
        for h in HAND[autopilot]:
            p = published.get(h.name)
            if p is None or (h.value, h.type, h.min, h.max) != (p.value, p.type, p.min, p.max):
                differing.add(h.name)
        assert differing == set(DIFFERENCES[autopilot]), autopilot
        # the hand entry wins in the personality, with the table's unit
        served = {p.name: p for p in PERSONALITIES[autopilot].params}
        for h in HAND[autopilot]:
            assert (served[h.name].value, served[h.name].min, served[h.name].max) == (
                h.value,
                h.min,
                h.max,
            )
            if h.name in published:
                assert served[h.name].unit == published[h.name].unit


@pytest.mark.parametrize(
    ("autopilot", "name", "value", "type_", "lo", "hi", "unit"),
    [
        ("px4", "MPC_XY_VEL_MAX", 12.0, R32, 0.0, 20.0, "m/s"),
        ("px4", "MPC_TILTMAX_AIR", 45.0, R32, 20.0, 89.0, "deg"),
        ("px4", "COM_RC_LOSS_T", 0.5, R32, 0.0, 35.0, "s"),
        ("px4", "BAT1_V_EMPTY", 3.6, R32, None, None, "V"),  # battery module.yaml, ${i} = 1
        ("px4", "GF_ACTION", 2.0, I32, 0.0, 5.0, ""),
        ("px4", "RC1_MIN", 1000.0, R32, 800.0, 1500.0, "us"),
        ("px4", "MAV_TYPE", 2.0, I32, 0.0, 22.0, ""),  # rc.mc_defaults over the firmware's 0
        ("ardupilot", "WPNAV_SPEED", 1000.0, R32, 20.0, 2000.0, "cm/s"),
        ("ardupilot", "ANGLE_MAX", 3000.0, I16, 1000.0, 8000.0, "cdeg"),
        ("ardupilot", "FENCE_RADIUS", 300.0, R32, 30.0, 10000.0, "m"),
        ("ardupilot", "RC1_MIN", 1100.0, I16, 800.0, 2200.0, "PWM"),
        ("ardupilot", "FS_THR_ENABLE", 1.0, I8, 0.0, 7.0, ""),  # @Values only: 0..7
        ("ardupilot", "ARMING_CHECK", 1.0, I32, None, None, ""),  # a bitmask: no range
        ("ardupilot", "BATT_MONITOR", 4.0, I8, 0.0, 29.0, ""),  # SITL copter.parm over 0
    ],
)
def test_well_known_parameters_have_their_published_facts(
    autopilot: str,
    name: str,
    value: float,
    type_: int,
    lo: float | None,
    hi: float | None,
    unit: str,
) -> None:
    spec = PERSONALITIES[autopilot].param_spec(name)
    assert (spec.value, spec.type, spec.min, spec.max, spec.unit) == (value, type_, lo, hi, unit)


def test_merge_keeps_hand_order_first_and_takes_the_table_unit() -> None:
    table = (ParamSpec("A", 1.0, R32, 0, 2, "m"), ParamSpec("B", 2.0, I32, None, None, "s"))
    hand = (ParamSpec("B", 3.0, I32, 0, 9), ParamSpec("C", 1.0, R32))
    out = merged(table, hand, (("A", 1.5),))
    assert out == (
        ParamSpec("B", 3.0, I32, 0, 9, "s"),
        ParamSpec("C", 1.0, R32),
        ParamSpec("A", 1.5, R32, 0, 2, "m"),
    )


def test_generator_reads_px4_metadata(tmp_path: Path) -> None:
    src = tmp_path / "src" / "modules" / "demo"
    src.mkdir(parents=True)
    (src / "demo_params.c").write_text(
        "/**\n * Speed\n *\n * @unit m/s\n * @min 0.5\n * @max 8\n * @group Demo\n */\n"
        "PARAM_DEFINE_FLOAT(DEMO_SPEED, 2.5f);\n\n"
        "/**\n * Action\n *\n * @value 0 None\n * @value 3 Land\n */\n"
        "PARAM_DEFINE_INT32(DEMO_ACT, 3);\n"
    )
    (src / "module.yaml").write_text(
        "__max: &max 2\nmodule_name: demo\nparameters:\n  - group: Demo\n    definitions:\n"
        "      DEMO${i}_V:\n        description:\n          short: Volts\n          long: |\n"
        "            text: not a key\n        type: float\n        unit: V\n        min: 1\n"
        "        num_instances: *max\n        instance_start: 1\n        default: [3.5, 3.7]\n"
        "      DEMO_EN:\n        type: boolean\n        default: true\n"
    )
    rows = {r.name: r for r in gen.px4_rows(tmp_path, [])}
    assert rows["DEMO_SPEED"] == gen.Row("DEMO_SPEED", "REAL32", 2.5, 0.5, 8.0, "m/s")
    assert rows["DEMO_ACT"] == gen.Row("DEMO_ACT", "INT32", 3.0, 0.0, 3.0, "")
    assert rows["DEMO1_V"] == gen.Row("DEMO1_V", "REAL32", 3.5, 1.0, None, "V")
    assert rows["DEMO2_V"].default == 3.7
    assert rows["DEMO_EN"] == gen.Row("DEMO_EN", "INT32", 1.0, 0.0, 1.0, "")


def test_generator_reads_ardupilot_metadata(tmp_path: Path) -> None:
    copter, lib = tmp_path / "ArduCopter", tmp_path / "libraries" / "AC_Demo"
    copter.mkdir()
    lib.mkdir(parents=True)
    (copter / "config.h").write_text(
        "#if FRAME_CONFIG == HELI_FRAME\n # define DEMO_ALT 99\n#else\n"
        " # define DEMO_ALT 1500 // cm\n#endif\n"
    )
    (copter / "Parameters.h").write_text("    AP_Int32 demo_alt;\n")
    (copter / "Parameters.cpp").write_text(
        "    // @Param: DEMO_ALT\n    // @Units: cm\n    // @Range: 200 300000\n"
        '    GSCALAR(demo_alt, "DEMO_ALT", DEMO_ALT),\n'
        "    // @Group: DMO_\n    // @Path: ../libraries/AC_Demo/AC_Demo.cpp\n"
    )
    (lib / "AC_Demo.h").write_text(
        "enum class Kind { NONE = 0, FAST, SLOW };\nclass AC_Demo {\n    AP_Float _speed;\n"
        "    AP_Enum<Kind> _kind;\n};\n"
    )
    (lib / "AC_Demo.cpp").write_text(
        "#define DEMO_SPEED 2.0f * 100\n"
        "    // @Param: SPEED\n    // @Units: cm/s\n"
        '    AP_GROUPINFO("SPEED", 0, AC_Demo, _speed, DEMO_SPEED),\n'
        "    // @Param: KIND\n    // @Values: 0:None,1:Fast\n    // @Values{Copter}: 2:Slow\n"
        '    AP_GROUPINFO("KIND", 1, AC_Demo, _kind, float(Kind::SLOW)),\n'
        "    // @Param{Plane}: PLANE\n"
        '    AP_GROUPINFO("PLANE", 2, AC_Demo, _speed, 1),\n'
    )
    rows = {r.name: r for r in gen.copter_rows(tmp_path, [])}
    assert rows == {
        "DEMO_ALT": gen.Row("DEMO_ALT", "INT32", 1500.0, 200.0, 300000.0, "cm"),
        "DMO_SPEED": gen.Row("DMO_SPEED", "REAL32", 200.0, None, None, "cm/s"),
        "DMO_KIND": gen.Row("DMO_KIND", "INT8", 2.0, 0.0, 2.0, ""),
    }


def test_start_parameters_keep_to_the_table() -> None:
    # --param / scenario params: a table parameter is taken, outside its range refused
    sw = Swarm(SwarmConfig(vehicles=specs_for(1, "ardupilot"), params={"FENCE_RADIUS": 150.0}))
    assert sw.vehicles[0].params["FENCE_RADIUS"] == 150.0
    assert sw.nodes[0].params.get("FENCE_RADIUS").value == 150.0
    with pytest.raises(ValueError, match="MPC_TILTMAX_AIR"):
        Swarm(SwarmConfig(vehicles=specs_for(1, "px4"), params={"MPC_TILTMAX_AIR": 95.0}))


def test_vehicles_share_the_default_params_and_keep_their_own_writes() -> None:
    sw = Swarm(SwarmConfig(vehicles=specs_for(3, "px4")))
    a, b = sw.nodes[0].params, sw.nodes[1].params
    assert a.get("MPC_TILTMAX_AIR") is b.get("MPC_TILTMAX_AIR")  # one object for the default
    assert a.get("MAV_SYS_ID").value == 1
    assert b.get("MAV_SYS_ID").value == 2
    sid = sw.vehicles[0].system_id
    sw.handle(0, stamp(mav.MAVLink_param_set_message(sid, 1, b"MPC_TILTMAX_AIR", 30.0, R32)))
    sw.run_steps(2)
    assert a.get("MPC_TILTMAX_AIR").value == 30.0
    assert b.get("MPC_TILTMAX_AIR").value == 45.0
    assert sw.vehicles[1].params["MPC_TILTMAX_AIR"] == 45.0


def _param_session(sim: RunningSim, name: str, good: float, bad: float) -> list[float]:
    """Blocking pymavlink session: PARAM_SET good, then bad; the PARAM_VALUE answers."""
    m = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{sim.gcs_port}", source_system=255, source_component=190
    )
    try:
        assert m.wait_heartbeat(timeout=10) is not None
        ptype = sim.vehicle(1).p.param_spec(name).type
        answers = []
        for value in (good, bad):
            m.mav.param_set_send(1, 1, name.encode(), value, ptype)
            end = time.monotonic() + 5
            while time.monotonic() < end:
                msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
                if msg is not None and msg.param_id == name:
                    answers.append(float(msg.param_value))
                    break
        return answers
    finally:
        m.close()


@pytest.mark.parametrize(
    ("autopilot", "name", "good", "bad"),
    [("ardupilot", "FENCE_RADIUS", 150.0, 20000.0), ("px4", "MPC_TILTMAX_AIR", 30.0, 95.0)],
)
async def test_param_set_of_a_table_parameter_over_mavlink(
    autopilot: str, name: str, good: float, bad: float
) -> None:
    async with running_sim(1, autopilot, 5.0) as sim:
        answers = await asyncio.to_thread(_param_session, sim, name, good, bad)
        # taken, then refused with the value it holds (both autopilots' way)
        assert answers == [pytest.approx(good), pytest.approx(good)]
        assert sim.vehicle(1).params[name] == pytest.approx(good)


mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
async def test_mavsdk_get_all_params_returns_the_table(autopilot: str) -> None:
    personality = ARDUCOPTER if autopilot == "ardupilot" else PX4
    async with running_sim(1, autopilot, 5.0) as sim:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{sim.gcs_port}")
            system = None
            for _ in range(200):
                systems = [s for s in await m.get_systems() if await s.has_autopilot()]
                if systems:
                    system = systems[0]
                    break
                await asyncio.sleep(0.05)
            assert system is not None, "MAVSDK found no autopilot"
            got = await asyncio.wait_for(ParamAsync(system).get_all_params(), 60)
    ints = {p.name: p.value for p in got.int_params}
    floats = {p.name: p.value for p in got.float_params}
    want_int = {p.name: p.value for p in personality.params if p.type != R32}
    want_float = {p.name: p.value for p in personality.params if p.type == R32}
    want_int[personality.sysid_param] = 1.0
    assert ints == pytest.approx(want_int)
    assert floats == pytest.approx(want_float)
