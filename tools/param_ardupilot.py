"""ArduCopter's parameter metadata, read as ``Tools/autotest/param_metadata/param_parse.py``
reads it: the ``// @Param:`` blocks (``@Units``, ``@Range``, ``@Values``; ``{Vehicle}``
variants for Copter) of ``ArduCopter/Parameters.cpp`` and of the library files that its
``@Group``/``@Path`` lines name, recursively, with the group prefixes. The default is the last
argument of the ``AP_GROUPINFO*``/``GSCALAR``/``ASCALAR`` that follows a block (``#define``s of
a multicopter build and enumerations resolved), the type the ``AP_Int8``/``AP_Int16``/
``AP_Int32``/``AP_Float``/``AP_Enum`` declaration of its variable. Part of
``tools/gen_param_tables.py``."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

from mavswarm.mavlink.dialect import mavlink as mav
from tools.param_meta import INT8, INT16, INT32, REAL32, Row, evaluate, number, range_of_values

# -- ArduPilot ------------------------------------------------------------------------------

_AP_TAG = re.compile(r"\s*//\s*@(\w+)(?:\{([^}]*)\})?\s*:\s*(.*)")
_AP_ENTRY = re.compile(r"\b(AP_GROUPINFO\w*|GSCALAR|ASCALAR)\s*\(")
_AP_TYPES = {"Int8": INT8, "Int16": INT16, "Int32": INT32, "Float": REAL32, "Enum": INT8}
_AP_TYPES["Enum16"] = INT16
_DEFINE = re.compile(r"\s*#\s*define\s+(\w+)\s+(.+?)\s*(?://.*|/\*.*)?$")
_COND = re.compile(r"\s*#\s*(if|ifdef|ifndef|elif|else|endif)\b(.*)")


def _copter_build(cond: str) -> bool:
    """Whether an ``#if`` condition holds for a multicopter ArduCopter build (feature switches
    and unknown conditions count as on, other vehicles and helicopters as off)."""
    if "HELI" in cond or "!APM_BUILD_TYPE(APM_BUILD_ArduCopter)" in cond.replace(" ", ""):
        return False
    builds = re.findall(r"APM_BUILD_(\w+)", cond.replace("APM_BUILD_TYPE", ""))
    if builds and not any(b in ("ArduCopter", "COPTER_OR_HELI") for b in builds):
        return False
    return "CONFIG_HAL_BOARD == HAL_BOARD_SITL" not in cond and "== 0" not in cond


def _active_defines(text: str) -> Iterator[tuple[str, str]]:
    """The ``#define``s of a C file that a multicopter ArduCopter build sees."""
    stack: list[tuple[bool, bool]] = []  # (this branch active, some branch taken)
    for line in text.replace("\\\n", " ").splitlines():
        m = _COND.match(line)
        if m:
            kind, cond = m.group(1), m.group(2)
            if kind in ("if", "ifdef", "ifndef"):
                ok = kind != "if" or _copter_build(cond)
                stack.append((ok, ok))
            elif stack and kind == "elif":
                taken = stack[-1][1]
                ok = not taken and _copter_build(cond)
                stack[-1] = (ok, taken or ok)
            elif stack and kind == "else":
                stack[-1] = (not stack[-1][1], True)
            elif stack and kind == "endif":
                stack.pop()
            continue
        if all(active for active, _ in stack):
            d = _DEFINE.match(line)
            if d:
                yield d.group(1), d.group(2)


def _args(text: str) -> list[str]:
    """The top-level comma-separated arguments of the call that ``text`` opens."""
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch == "(":
            depth += 1
            if depth == 1:
                continue
        elif ch == ")":
            depth -= 1
            if depth == 0:
                out.append(cur.strip())
                return out
        if ch == "," and depth == 1:
            out.append(cur.strip())
            cur = ""
        elif depth >= 1:
            cur += ch
    return out


class _Copter:
    """The ArduCopter parameter tree of one ArduPilot checkout, read as param_parse.py does."""

    def __init__(self, root: Path, skipped: list[str]) -> None:
        self.root = root
        self.skipped = skipped
        self._defines: dict[Path, dict[str, str]] = {}
        self._decls: dict[Path, dict[str, str]] = {}
        self._enums: dict[Path, dict[str, float]] = {}
        self._seen: set[tuple[Path, str]] = set()

    def _dir_texts(self, d: Path) -> list[str]:
        files = sorted(d.glob("*.h")) + sorted(d.glob("*.cpp"))
        return [f.read_text(errors="replace") for f in files]

    def defines(self, d: Path) -> dict[str, str]:
        if d not in self._defines:
            found: dict[str, str] = {}
            for text in self._dir_texts(d) + self._global_texts():
                for name, val in _active_defines(text):
                    found.setdefault(name, val)
            self._defines[d] = found
        return self._defines[d]

    def _global_texts(self) -> list[str]:
        dirs = (
            "ArduCopter",
            "libraries/AP_Vehicle",
            "libraries/AP_Logger",
            "libraries/GCS_MAVLink",
            "libraries/AP_Motors",
            "libraries/AP_Math",
        )
        return [t for sub in dirs for t in self._dir_texts(self.root / sub)]

    def declarations(self, d: Path) -> dict[str, str]:
        if d not in self._decls:
            found: dict[str, str] = {}
            pat = re.compile(
                r"\bAP_(Int8|Int16|Int32|Float|Enum16|Enum)\b(?:<[^>]*>)?\s+(\w+)\s*(?:\[[^\]]*\])?\s*;"
            )
            for text in self._dir_texts(d) + self._global_texts():
                for kind, var in pat.findall(text):
                    found.setdefault(var, _AP_TYPES[kind])
            self._decls[d] = found
        return self._decls[d]

    def enums(self, d: Path) -> dict[str, float]:
        """``Enum::MEMBER`` -> value for the enumerations of ``d`` and ArduCopter/."""
        if d not in self._enums:
            found: dict[str, float] = {}
            pat = re.compile(r"enum\s+(?:class\s+)?(\w+)[^{;]*\{([^}]*)\}", re.S)
            for text in self._dir_texts(d) + self._global_texts():
                for ename, body in pat.findall(text):
                    nxt = 0.0
                    for item in re.sub(r"//[^\n]*|/\*.*?\*/", "", body, flags=re.S).split(","):
                        m = re.match(r"\s*(\w+)\s*(?:=\s*(.+))?", item)
                        if not m:
                            continue
                        v = evaluate(m.group(2)) if m.group(2) else nxt
                        if v is None:
                            break
                        found.setdefault(f"{ename}::{m.group(1)}", v)
                        found.setdefault(m.group(1), v)
                        nxt = v + 1
            self._enums[d] = found
        return self._enums[d]

    def value(self, expr: str, d: Path) -> float | None:
        defs = self.defines(d)
        enums = self.enums(d)
        for name in set(re.findall(r"\bMAV_\w+", expr)):  # the MAVLink enums (common.xml)
            if isinstance(getattr(mav, name, None), int):
                expr = re.sub(rf"\b{name}\b", str(getattr(mav, name)), expr)
        for _ in range(10):
            for ref in re.findall(r"(?:\w+::)*\w+", expr):
                short = "::".join(ref.split("::")[-2:])
                for key in (short, ref.split("::")[-1]):
                    if key in enums and not key[0].isdigit():
                        expr = re.sub(
                            rf"(?<![\w:]){re.escape(ref)}(?![\w:])", repr(enums[key]), expr
                        )
                        break
            v = evaluate(expr)
            if v is not None:
                return v
            names = set(re.findall(r"[A-Za-z_]\w*", expr)) & set(defs)
            if not names:
                return None
            for n in names:
                expr = re.sub(rf"\b{n}\b", f"({defs[n]})", expr)
        return None

    def rows(self, path: Path, prefix: str, depth: int = 0) -> Iterator[Row]:
        key = (path.resolve(), prefix)
        if depth > 6 or key in self._seen or not path.is_file() or "Heli" in path.name:
            return
        self._seen.add(key)
        lines = path.read_text(errors="replace").splitlines()
        block: dict[str, str] | None = None
        group: str | None = None
        for i, line in enumerate(lines):
            tag = _AP_TAG.match(line)
            if tag:
                field, vehicles, val = tag.group(1), tag.group(2), tag.group(3).strip()
                if vehicles and "Copter" not in vehicles:
                    if field == "Param":
                        block = None
                    continue
                if field == "Param":
                    block = {"Param": val}
                elif field == "Group":
                    group, block = val, None
                elif field == "Path" and group is not None:
                    for sub in val.split(","):
                        yield from self.rows(path.parent / sub.strip(), prefix + group, depth + 1)
                    group = None
                elif block is not None and field in ("Values", "Bitmask") and field in block:
                    block[field] += "," + val
                elif block is not None and (vehicles or field not in block):
                    block[field] = val
                continue
            entry = _AP_ENTRY.search(line)
            if entry and block is not None:
                block["Param"] = prefix + block["Param"]
                row = self._row(block, "\n".join(lines[i : i + 6])[entry.start() :], entry, path)
                if row is not None:
                    yield row
                block = None

    def _row(
        self, block: dict[str, str], call: str, entry: re.Match[str], path: Path
    ) -> Row | None:
        args = _args(call[len(entry.group(1)) :])
        if entry.group(1).startswith("AP_GROUPINFO"):
            if len(args) < 5:
                return None
            var, default_text = args[3], args[4]
        else:
            if len(args) < 3:
                return None
            var, default_text = args[0], args[2]
        name = block["Param"]
        var = re.sub(r"\[.*?\]", "", var).split(".")[-1].strip()
        typ = self.declarations(path.parent).get(var)
        default = self.value(default_text, path.parent)
        if typ is None or default is None:
            self.skipped.append(f"{name} {var}={default_text} ({path.name})")
            return None
        lo = hi = None
        rng = block.get("Range", "").split()
        if len(rng) >= 2:
            lo, hi = number(rng[0]), number(rng[1])
        if lo is None and hi is None and "Values" in block:
            keys = [number(kv.split(":")[0]) for kv in block["Values"].split(",") if ":" in kv]
            lo, hi = range_of_values([k for k in keys if k is not None])
        return Row(name, typ, default, lo, hi, block.get("Units", ""))


def copter_rows(root: Path, skipped: list[str]) -> Iterator[Row]:
    yield from _Copter(root, skipped).rows(root / "ArduCopter" / "Parameters.cpp", "")
