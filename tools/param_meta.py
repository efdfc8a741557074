"""What the parameter-table generator (``tools/gen_param_tables.py``) shares between its two
source readers: the row it extracts, and C constant expressions evaluated as numbers."""

from __future__ import annotations

import ast
import operator
import re
from dataclasses import dataclass

INT8, INT16, INT32, REAL32 = "INT8", "INT16", "INT32", "REAL32"


@dataclass(frozen=True)
class Row:
    name: str
    type: str
    default: float
    min: float | None
    max: float | None
    unit: str


# -- numbers ----------------------------------------------------------------------------------

_OPS = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.LShift: operator.lshift,
    ast.BitOr: operator.or_,
}


def evaluate(expr: str) -> float | None:
    """A C constant expression of numbers and + - * / << |; None when it is not one."""
    text = re.sub(r"(?<=[0-9.])[fFuUlL]+\b", "", expr.strip())
    text = re.sub(r"\((float|int|int8_t|int16_t|int32_t|uint8_t|uint16_t|uint32_t)\)", "", text)
    text = re.sub(r"\b(float|int8_t|int16_t|int32_t|uint8_t|uint16_t|uint32_t)\(", "(", text)
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError:
        return None

    def ev(node: ast.AST) -> float:
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, int | float):
            return float(node.value)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
            v = ev(node.operand)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
            a, b = ev(node.left), ev(node.right)
            if isinstance(node.op, ast.LShift | ast.BitOr):
                return float(_OPS[type(node.op)](int(a), int(b)))
            return float(_OPS[type(node.op)](a, b))
        raise ValueError(ast.dump(node))

    try:
        return ev(tree)
    except (ValueError, ZeroDivisionError):
        return None


def number(text: str) -> float | None:
    return evaluate(text) if text.strip() else None


def range_of_values(keys: list[float]) -> tuple[float | None, float | None]:
    return (min(keys), max(keys)) if keys else (None, None)
