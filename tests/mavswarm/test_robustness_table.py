"""The malformed-input table of ``docs/robustness.md``, run as a user runs it.

Every case writes its files into an empty directory, runs the command line in-process
(``mavswarm.cli.main`` or the stub's ``sim.cli.main``, as the ``mavswarm`` and
``mavswarm-sim`` entry points do) and checks what a user sees: a refused case exits non-zero
with exactly one line on stderr that names the file (and the field or line), never a
traceback; an accepted case exits 0. The same table renders the document; the test fails when
the committed document differs. Rewrite it with

    python tests/mavswarm/test_robustness_table.py --regen

``before`` is what the same input did before issue 10 was fixed (measured on a6c0600).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "robustness.md"
MISSIONS = ROOT / "missions"

Content = str | bytes | int  # int: a sparse file of that many zero bytes


@dataclass(frozen=True)
class Case:
    fmt: str
    what: str
    argv: tuple[str, ...]  # argv[0]: "mavswarm" or "mavswarm-sim"
    files: dict[str, Content]
    before: str
    expect: str = ""  # must appear in the error line (the field or line it names)
    ok: bool = False  # an accepted case: exit 0
    out_must_not_exist: str = ""  # a file the command must not have written
    names: str = ""  # what the error line must name (default: the first file)


@dataclass
class Outcome:
    rc: int
    stdout: str
    stderr: str
    problems: list[str] = field(default_factory=list)


def _scenario(**changes: object) -> str:
    doc = json.loads((MISSIONS / "sim-two-drones.json").read_text())
    for key, value in changes.items():
        if "." in key:
            outer, inner = key.split(".")
            doc[outer][inner] = value
        else:
            doc[key] = value
    return json.dumps(doc)


def _pois(*positions: list[float]) -> list[dict[str, object]]:
    return [{"position": list(p)} for p in positions]


def _instances(**changes: object) -> str:
    doc: dict[str, object] = {
        "grid": None,
        "starts": [[0, 0]],
        "pois": [[1, 2, 1], [3, 4, 0], [5, 1, 0]],
    }
    doc.update(changes)
    return json.dumps([doc])


WPL = "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488\t1\n"


def _wpl(
    p: str = "0\t0\t0\t0", x: str = "47.3981", y: str = "8.5461", z: str = "10", frame: int = 3
) -> str:
    return WPL + f"1\t0\t{frame}\t16\t{p}\t{x}\t{y}\t{z}\t1\n"


DEEP = "[" * 100_000 + "]" * 100_000
DIGITS = "9" * 401
WALLS = [
    {"type": "box", "min": [20, 20], "max": [30, 21]},
    {"type": "box", "min": [20, 29], "max": [30, 30]},
    {"type": "box", "min": [20, 21], "max": [21, 29]},
    {"type": "box", "min": [29, 21], "max": [30, 29]},
]
OK_INST = json.dumps([{"grid": 5, "starts": [[0, 0]], "pois": [[1, 2, 1], [3, 4, 0]]}])

PLAN = ("mavswarm", "plan", "s.json")
SIM = ("mavswarm-sim", "--scenario", "s.json", "--quiet")
ASSIGN = ("mavswarm", "assign", "i.json", "--policy", "nearest", "--out", "o.json")
SHOW = ("mavswarm", "mission", "show", "m.waypoints")

CASES: list[Case] = [
    # --- scenario files: mavswarm plan -------------------------------------------------------
    Case(
        "scenario",
        "nested 100,000 levels deep",
        PLAN,
        {"s.json": DEEP},
        "traceback (RecursionError)",
        "nested too deeply",
    ),
    Case(
        "scenario",
        "a 401-digit integer (`area.max[0]`)",
        PLAN,
        {"s.json": _scenario(area={"min": [-5, -5], "max": [int(DIGITS), 40]})},
        "traceback (OverflowError)",
        "area.max[0]",
    ),
    Case(
        "scenario",
        "area of +-1e300 m",
        PLAN,
        {"s.json": _scenario(area={"min": [-1e300, -1e300], "max": [1e300, 1e300]})},
        "`mavswarm plan: Maximum allowed dimension exceeded` (no file, no field)",
        "area.min[0]",
    ),
    Case(
        "scenario",
        "area of 10^4 x 10^4 m",
        PLAN,
        {
            "s.json": _scenario(
                area={"min": [0, 0], "max": [10000, 10000]},
                vehicles=[{"spawn": [1, 1]}, {"spawn": [1, 5]}],
            )
        },
        "no answer after 60 s (the issue: MemoryError after 40 s)",
        "20 m per cell",
    ),
    Case(
        "scenario",
        "`pois: []`",
        PLAN,
        {"s.json": _scenario(pois=[])},
        "traceback (ZeroDivisionError) after the simulation",
        "pois",
    ),
    Case(
        "scenario",
        "area of 10^4 x 10^4 m, `mission plan`",
        ("mavswarm", "mission", "plan", "s.json", "--policy", "nearest", "--out", "d"),
        {
            "s.json": _scenario(
                area={"min": [0, 0], "max": [10000, 10000]},
                vehicles=[{"spawn": [1, 1]}, {"spawn": [1, 5]}],
            )
        },
        "no answer after 100 s (at d5269ec: `mission plan` is newer than a6c0600)",
        "20 m per cell",
    ),
    Case(
        "scenario",
        "a PoI inside an obstacle",
        PLAN,
        {"s.json": _scenario(pois=_pois([12, 12]))},
        "ran 1500 ticks, exit 1: `ratio to LB_order (-1): -1500.000; to LB_free (inf): 0.000`",
        "pois[0].position",
    ),
    Case(
        "scenario",
        "a PoI on an obstacle's face (its lattice cell is blocked)",
        PLAN,
        {"s.json": _scenario(pois=_pois([10, 12]))},
        "exit 0: `ratio to LB_order (-1): -11.000; to LB_free (inf): 0.000`",
        "pois[0].position",
    ),
    Case(
        "scenario",
        "a PoI walled in by obstacles",
        (*PLAN, "--drones", "1"),
        {"s.json": _scenario(obstacles=WALLS, pois=_pois([25.5, 25.5]))},
        "ran 1500 ticks, exit 1: `ratio to LB_order (-1): -1500.000; to LB_free (inf): 0.000`",
        "pois[0].position",
    ),
    Case(
        "scenario",
        "a 200 MB file (sparse, zero bytes)",
        PLAN,
        {"s.json": 200_000_000},
        "`line 1 column 1: invalid JSON: Expecting value` after reading all 200 MB; a real "
        "200 MB scenario (4.3 million PoI): no answer after 60 s",
        "file too large",
    ),
    Case(
        "scenario",
        "`--plot` into a missing directory",
        (*PLAN, "--plot", "nodir/t.png"),
        {"s.json": _scenario()},
        "traceback (FileNotFoundError) after the whole simulation",
        "--plot",
        names="nodir/t.png",
    ),
    Case(
        "scenario",
        "`--drones 0`",
        (*PLAN, "--drones", "0"),
        {"s.json": _scenario()},
        "exit 0: flew both drones",
        "--drones: expected 1..2",
    ),
    Case(
        "scenario",
        "UTF-8 byte-order mark",
        PLAN,
        {"s.json": b"\xef\xbb\xbf" + _scenario(name="bom").encode()},
        "`line 1 column 1: invalid JSON: Unexpected UTF-8 BOM (decode using utf-8-sig)`",
        ok=True,
    ),
    # --- scenario files: the stub --------------------------------------------------------------
    Case(
        "scenario",
        "a 401-digit integer, stub",
        SIM,
        {"s.json": _scenario(params={"cruise_alt_m": int(DIGITS)})},
        "traceback (OverflowError)",
        "params.cruise_alt_m",
    ),
    Case(
        "scenario",
        "a PoI inside an obstacle, stub",
        SIM,
        {"s.json": _scenario(pois=_pois([12, 12]))},
        "started (killed after 45 s); the PoI can never be mapped",
        "pois[0].position",
    ),
    Case(
        "scenario",
        "a spawn inside an obstacle, stub",
        SIM,
        {"s.json": _scenario(vehicles=[{"spawn": [11, 11]}])},
        "started (killed after 45 s) with the vehicle in the box",
        "vehicles[0].spawn",
    ),
    Case(
        "scenario",
        "a 200 MB file (sparse), stub",
        SIM,
        {"s.json": 200_000_000},
        "`line 1 column 1: invalid JSON: Expecting value` after reading all 200 MB",
        "file too large",
    ),
    # --- instance files: mavswarm assign --------------------------------------------------------
    Case(
        "instances",
        "nested 100,000 levels deep",
        ASSIGN,
        {"i.json": DEEP},
        "traceback (RecursionError)",
        "nested too deeply",
        out_must_not_exist="o.json",
    ),
    Case(
        "instances",
        "a 401-digit coordinate",
        ASSIGN,
        {"i.json": _instances().replace("[1, 2, 1]", f"[{DIGITS}, 2, 1]")},
        "traceback (OverflowError)",
        "instances[0].pois[0][0]",
        out_must_not_exist="o.json",
    ),
    Case(
        "instances",
        "coordinates of 1e308 (`nearest`)",
        ASSIGN,
        {"i.json": _instances(pois=[[1e308, 1e308, 1], [-1e308, 4, 0], [5, 1, 0]])},
        "traceback (ValueError: orders must cover every PoI exactly once)",
        "instances[0].pois[0][0]",
        out_must_not_exist="o.json",
    ),
    Case(
        "instances",
        "coordinates of 1e308 (`pointer`)",
        ("mavswarm", "assign", "i.json", "--policy", "pointer", "--out", "o.json"),
        {"i.json": _instances(pois=[[1e308, 1e308, 1], [-1e308, 4, 0], [5, 1, 0]])},
        'exit 0, wrote `"steps": Infinity` (not JSON)',
        "instances[0].pois[0][0]",
        out_must_not_exist="o.json",
    ),
    Case(
        "instances",
        "step 1e-320",
        ASSIGN,
        {"i.json": _instances(step=1e-320)},
        '`nearest`/`exact`: traceback (ValueError); the others wrote `"steps": Infinity`',
        "instances[0].step",
        out_must_not_exist="o.json",
    ),
    Case(
        "instances",
        "grid 10^18",
        ASSIGN,
        {
            "i.json": json.dumps(
                [{"grid": 10**18, "starts": [[0, 0]], "pois": [[10**18 - 1, 2, 1], [3, 4, 0]]}]
            )
        },
        "`instances[0].pois[0][0]: expected an integer cell coordinate "
        "0..999999999999999999, got 999999999999999999`",
        "instances[0].grid",
        out_must_not_exist="o.json",
    ),
    Case(
        "instances",
        "1,001 PoI in one instance",
        ASSIGN,
        {
            "i.json": json.dumps(
                [
                    {
                        "grid": 40,
                        "starts": [[0, 0], [39, 39]],
                        "pois": [[i % 40, i // 40, 0] for i in range(1001)],
                    }
                ]
            )
        },
        "no answer after 45 s (the issue: 1,000 PoI, no answer in 300 s)",
        "instances[0].pois",
        out_must_not_exist="o.json",
    ),
    Case(
        "instances",
        "`--out` into a missing directory",
        (*ASSIGN[:-1], "nodir/o.json"),
        {"i.json": OK_INST},
        "traceback (FileNotFoundError) after the work",
        "--out",
        names="nodir/o.json",
    ),
    Case(
        "instances",
        "`--out` onto a directory",
        (*ASSIGN[:-1], "."),
        {"i.json": OK_INST},
        "traceback (OSError: Device or resource busy) after the work",
        "--out",
        names=".",
    ),
    Case(
        "instances",
        "`--checkpoint` that is not a checkpoint",
        (
            "mavswarm",
            "assign",
            "i.json",
            "--policy",
            "pointer",
            "--checkpoint",
            "c.pt",
            "--out",
            "o.json",
        ),
        {"i.json": OK_INST, "c.pt": DEEP},
        "traceback (UnpicklingError)",
        "--checkpoint: not a mavswarm checkpoint",
        names="c.pt",
        out_must_not_exist="o.json",
    ),
    Case(
        "instances",
        "`--decode beam:100000` (`pointer`)",
        (
            "mavswarm",
            "assign",
            "i.json",
            "--policy",
            "pointer",
            "--decode",
            "beam:100000",
            "--out",
            "o.json",
        ),
        {"i.json": OK_INST},
        "exit 0 after 9 s on this 2-PoI instance (K unbounded)",
        "K = 1..1024",
        names="mavswarm assign: error",
    ),
    # --- mavswarm train -------------------------------------------------------------------------
    Case(
        "train",
        "`--grid 100000`",
        (
            "mavswarm",
            "train",
            "--policy",
            "pointer",
            "--grid",
            "100000",
            "--iterations",
            "1",
            "--out",
            "ckpt",
        ),
        {},
        "traceback (MemoryError: 18.6 TiB for the validation set)",
        "--grid must be within 1..31",
        names="mavswarm train: error",
    ),
    Case(
        "train",
        "`--batch 100000000`",
        (
            "mavswarm",
            "train",
            "--policy",
            "pointer",
            "--batch",
            "100000000",
            "--iterations",
            "1",
            "--out",
            "ckpt",
        ),
        {},
        "traceback (MemoryError: 18.6 GiB)",
        "--batch must be within 1..4096",
        names="mavswarm train: error",
    ),
    Case(
        "train",
        "`--minutes -1`",
        ("mavswarm", "train", "--policy", "pointer", "--minutes", "-1", "--out", "ckpt"),
        {},
        "exit 0 after 0 updates, wrote an untrained checkpoint",
        "--minutes must be within",
        names="mavswarm train: error",
    ),
    Case(
        "train",
        "`--init` that is not a checkpoint",
        (
            "mavswarm",
            "train",
            "--policy",
            "pointer",
            "--init",
            "c.pt",
            "--iterations",
            "1",
            "--out",
            "ckpt",
        ),
        {"c.pt": DEEP},
        "traceback (UnpicklingError)",
        "--init: not a mavswarm checkpoint",
    ),
    Case(
        "train",
        "`--out` is a file",
        ("mavswarm", "train", "--policy", "pointer", "--iterations", "1", "--out", "f.txt"),
        {"f.txt": "x"},
        "traceback (FileExistsError)",
        "is a file",
        names="mavswarm train: error: --out f.txt",
    ),
    # --- waypoint files: mavswarm mission show (read_waypoints before) --------------------------
    Case(
        "waypoints",
        "latitude 500 (global frame)",
        SHOW,
        {"m.waypoints": WPL + "1\t0\t0\t16\t0\t0\t0\t0\t500\t8.5\t10\t1\n"},
        "accepted, clamped to 214.7483647 deg",
        "line 3",
    ),
    Case("waypoints", "z = inf", SHOW, {"m.waypoints": _wpl(z="inf")}, "accepted", "line 3"),
    Case(
        "waypoints",
        "param2 = -inf",
        SHOW,
        {"m.waypoints": _wpl(p="0\t-inf\t0\t0")},
        "accepted",
        "line 3",
    ),
    Case(
        "waypoints",
        "local x = 300 km (beyond int32 of 1e-4 m)",
        SHOW,
        {"m.waypoints": _wpl(frame=1, x="300000", y="0")},
        "accepted, clamped to 214,748.3647 m",
        "line 3",
    ),
    Case(
        "waypoints",
        "x = 1.5 in MAV_FRAME_MISSION (carried as an int)",
        SHOW,
        {"m.waypoints": WPL + "1\t0\t2\t178\t1\t5\t-1\t0\t1.5\t0\t0\t1\n"},
        "accepted, rounded to 2",
        "line 3",
    ),
    Case(
        "waypoints",
        "NaN in param1/param4 (MAVLink: use the default)",
        SHOW,
        {"m.waypoints": _wpl(p="nan\t0\t0\tnan")},
        "accepted",
        ok=True,
    ),
    Case(
        "waypoints",
        "UTF-8 byte-order mark",
        SHOW,
        {"m.waypoints": b"\xef\xbb\xbf" + _wpl().encode()},
        "`line 1: first line must be 'QGC WPL 110'` (misleading)",
        ok=True,
    ),
    # --- QGroundControl .plan files: mavswarm mission show -------------------------------------
    Case(
        ".plan",
        "nested 100,000 levels deep",
        ("mavswarm", "mission", "show", "m.plan"),
        {"m.plan": DEEP},
        "traceback (RecursionError), at 1bad1e0 (no .plan reader before)",
        "nested too deeply",
    ),
]


def _write(directory: Path, files: dict[str, Content]) -> None:
    for name, content in files.items():
        path = directory / name
        if isinstance(content, int):
            with path.open("wb") as fh:
                fh.truncate(content)  # sparse: no disk space used
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")


def _entry(name: str) -> Callable[[list[str]], int]:
    if name == "mavswarm-sim":
        from sim.cli import main as sim_main

        return sim_main
    from mavswarm.cli import main

    return main


def run_case(case: Case) -> Outcome:
    """Run one case in a fresh directory; the outcome and what is wrong with it."""
    with tempfile.TemporaryDirectory(prefix="robust-") as tmp:
        here = os.getcwd()
        os.chdir(tmp)
        out, err = io.StringIO(), io.StringIO()
        try:
            _write(Path(tmp), case.files)
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                try:
                    rc = _entry(case.argv[0])(list(case.argv[1:]))
                except SystemExit as exc:  # argparse errors
                    rc = exc.code if isinstance(exc.code, int) else 2
            leftover = case.out_must_not_exist and Path(case.out_must_not_exist).exists()
        finally:
            os.chdir(here)
    o = Outcome(rc, out.getvalue(), err.getvalue())
    lines = [ln for ln in o.stderr.splitlines() if ln.strip()]
    if lines and lines[0].startswith("usage:"):  # argparse: the usage, then one error line
        lines = [ln for ln in lines if ": error: " in ln]
    if "Traceback" in o.stderr:
        o.problems.append("a traceback")
    if case.ok:
        if rc != 0:
            o.problems.append(f"exit {rc}, expected 0: {o.stderr.strip()}")
        return o
    if rc == 0:
        o.problems.append("exit 0, expected an error")
    if len(lines) != 1:
        o.problems.append(f"{len(lines)} lines on stderr, expected one")
    names = case.names or next(iter(case.files))
    if not lines or f"{names}: " not in lines[0]:
        o.problems.append(f"the error does not name {names!r}")
    if case.expect not in o.stderr:
        o.problems.append(f"the error does not mention {case.expect!r}")
    if leftover:
        o.problems.append(f"{case.out_must_not_exist} was written")
    return o


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ").strip()


BEGIN, END = "<!-- table: generated by tests/mavswarm/test_robustness_table.py -->", "<!-- end -->"


def render(outcomes: list[tuple[Case, Outcome]], doc: str) -> str:
    """``doc`` with the text between the table markers replaced by the table."""
    rows = ["| format | input | command | before (a6c0600) | now |", "|---|---|---|---|---|"]
    for case, o in outcomes:
        cmd = " ".join(case.argv)
        last = o.stderr.strip().splitlines()[-1] if o.stderr.strip() else ""
        now = (
            f"accepted (exit 0){'; ' + last if last else ''}"
            if case.ok
            else f"exit {o.rc}: `{last}`"
        )
        rows.append(
            f"| {case.fmt} | {_cell(case.what)} | `{cmd}` | {_cell(case.before)} | {_cell(now)} |"
        )
    start, end = doc.index(BEGIN) + len(BEGIN), doc.index(END)
    return doc[:start] + "\n" + "\n".join(rows) + "\n" + doc[end:]


_DONE: dict[int, Outcome] = {}


@pytest.mark.parametrize("index", range(len(CASES)), ids=[f"{c.fmt}: {c.what}" for c in CASES])
def test_case(index: int) -> None:
    o = run_case(CASES[index])
    _DONE[index] = o
    assert not o.problems, f"{CASES[index].what}: {o.problems}; stderr: {o.stderr!r}"


def test_committed_document_matches_the_table() -> None:
    outcomes = [(c, _DONE.get(i) or run_case(c)) for i, c in enumerate(CASES)]
    have = DOC.read_text(encoding="utf-8")
    assert have == render(outcomes, have), (
        "docs/robustness.md is out of date: run "
        "python tests/mavswarm/test_robustness_table.py --regen"
    )


if __name__ == "__main__":
    if sys.argv[1:] != ["--regen"]:
        raise SystemExit("usage: python tests/mavswarm/test_robustness_table.py --regen")
    results = [(c, run_case(c)) for c in CASES]
    bad = [(c.what, o.problems) for c, o in results if o.problems]
    DOC.write_text(render(results, DOC.read_text(encoding="utf-8")), encoding="utf-8")
    print(f"wrote {DOC} ({len(results)} cases)")
    for what, problems in bad:
        print(f"FAILED {what}: {problems}", file=sys.stderr)
    raise SystemExit(1 if bad else 0)
