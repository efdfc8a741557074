"""PX4's parameter metadata, read as ``Tools/px4params`` (``srcparser.py``) reads it: the
``/** ... */`` comment before each ``PARAM_DEFINE_INT32/FLOAT(NAME, default)`` of the
``*_params.c`` files (``@min``, ``@max``, ``@unit``, ``@value``, ``@boolean``), and the
``parameters:`` section of the ``module.yaml`` files (``type``, ``default``, ``min``, ``max``,
``unit``, ``values``; ``${i}`` over ``num_instances`` from ``instance_start``). Part of
``tools/gen_param_tables.py``."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

from tools.param_meta import INT32, REAL32, Row, evaluate, number, range_of_values

# -- PX4 ------------------------------------------------------------------------------------

_PX4_DEFINE = re.compile(
    r"/\*\*((?:(?!\*/).)*)\*/\s*PARAM_DEFINE_(INT32|FLOAT)\(\s*(\w+)\s*,\s*([^)]*)\)", re.S
)


def px4_c_rows(text: str, skipped: list[str]) -> Iterator[Row]:
    """The PARAM_DEFINE_* of one ``*_params.c`` with the tags of the comment before each."""
    for m in _PX4_DEFINE.finditer(text):
        comment, kind, name, default_text = m.groups()
        default = evaluate(default_text)
        if default is None:
            skipped.append(f"{name} {default_text}")
            continue
        tags: dict[str, str] = {}
        values: list[float] = []
        for line in comment.splitlines():
            t = re.match(r"\s*\*?\s*@(\w+)\s*(.*)", line)
            if not t:
                continue
            tag, rest = t.group(1), t.group(2).strip()
            if tag == "value":
                v = number(rest.split()[0]) if rest else None
                if v is not None:
                    values.append(v)
            elif tag == "boolean":
                values.extend((0.0, 1.0))
            else:
                tags.setdefault(tag, rest)
        lo, hi = number(tags.get("min", "")), number(tags.get("max", ""))
        if lo is None and hi is None:
            lo, hi = range_of_values(values)
        typ = INT32 if kind == "INT32" else REAL32
        yield Row(name, typ, default, lo, hi, tags.get("unit", ""))


def _yaml_scalar(text: str) -> object:
    text = text.split(" #")[0].strip()
    if text.startswith("[") and text.endswith("]"):
        return [_yaml_scalar(x) for x in text[1:-1].split(",") if x.strip()]
    if text[:1] in "\"'" and text[-1:] == text[:1]:
        return text[1:-1]
    if text in ("true", "false"):
        return text == "true"
    v = evaluate(text) if re.fullmatch(r"[-+0-9.eE]+", text) else None
    return text if v is None else v


def mini_yaml(text: str) -> object:
    """The subset of YAML that PX4's module.yaml files use: block mappings and lists, flow
    lists, scalars, ``&anchor``/``*alias`` scalars, and ``|``/``>`` blocks (kept as text)."""
    anchors: dict[str, object] = {}
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    pos = 0

    def indent(ln: str) -> int:
        return len(ln) - len(ln.lstrip(" "))

    def value(raw: str, ind: int) -> object:
        nonlocal pos
        raw = raw.strip()
        anchor = None
        if raw.startswith("&"):
            anchor, _, raw = raw.partition(" ")
            raw = raw.strip()
        if raw.startswith("*"):
            return anchors.get(raw[1:].split()[0])
        if raw in ("|", ">", "|-", ">-"):
            while pos < len(lines) and indent(lines[pos]) > ind:
                pos += 1
            return ""
        if raw == "":
            out = (
                block(indent(lines[pos])) if pos < len(lines) and indent(lines[pos]) > ind else None
            )
        else:
            out = _yaml_scalar(raw)
        if anchor:
            anchors[anchor[1:]] = out
        return out

    def block(ind: int) -> object:
        nonlocal pos
        if lines[pos].lstrip().startswith("- "):
            items: list[object] = []
            while (
                pos < len(lines) and indent(lines[pos]) == ind and lines[pos].lstrip()[:2] == "- "
            ):
                ln = lines[pos]
                lines[pos] = " " * (ind + 2) + ln.lstrip()[2:]  # the item as a mapping
                items.append(block(ind + 2) if ":" in ln else _yaml_scalar(ln.lstrip()[2:]))
            return items
        mapping: dict[str, object] = {}
        while pos < len(lines) and indent(lines[pos]) == ind:
            key, _, raw = lines[pos].strip().partition(":")
            pos += 1
            mapping[key.strip().strip("\"'")] = value(raw, ind)
        return mapping

    return block(0) if lines else {}


def px4_yaml_rows(text: str) -> Iterator[Row]:
    """The parameters of one module.yaml (``${i}`` expanded over its instances)."""
    doc = mini_yaml(text)
    groups = doc.get("parameters", []) if isinstance(doc, dict) else []
    for group in groups if isinstance(groups, list) else []:
        defs = group.get("definitions", {}) if isinstance(group, dict) else {}
        for name, d in defs.items() if isinstance(defs, dict) else ():
            if not isinstance(d, dict):
                continue
            count = d.get("num_instances", 1)
            start = d.get("instance_start", 0)
            n = int(count) if isinstance(count, float) else 1
            s = int(start) if isinstance(start, float) else 0
            for k in range(n):
                default = d.get("default")
                if isinstance(default, list):
                    default = default[k] if k < len(default) else None
                if isinstance(default, bool):
                    default = float(default)
                if not isinstance(default, float):
                    continue
                kind = d.get("type")
                values = d.get("values")
                keys = [float(x) for x in values] if isinstance(values, dict) else []
                if kind == "boolean":
                    keys = [0.0, 1.0]
                lo, hi = d.get("min"), d.get("max")
                if not isinstance(lo, float) and not isinstance(hi, float):
                    lo, hi = range_of_values(keys)
                unit = d.get("unit", "")
                yield Row(
                    str(name).replace("${i}", str(s + k)),
                    REAL32 if kind == "float" else INT32,
                    default,
                    lo if isinstance(lo, float) else None,
                    hi if isinstance(hi, float) else None,
                    unit if isinstance(unit, str) else "",
                )


def px4_rows(root: Path, skipped: list[str]) -> Iterator[Row]:
    for path in sorted((root / "src").rglob("*params*.c")):
        yield from px4_c_rows(path.read_text(errors="replace"), skipped)
    for path in sorted((root / "src").rglob("module.yaml")):
        yield from px4_yaml_rows(path.read_text(errors="replace"))
