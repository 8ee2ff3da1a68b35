"""Arithmetic expressions in study files: a parameter derived from the varied ones
(`"ape.control_frequency" = "ratio * 10.0"`), a stop time that depends on the run, a
metric derived from other metrics (`"peak > 2 * eq1"`).

Parsed with `ast` and evaluated over a small whitelist (numbers, names, + - * / ** %,
comparisons, and/or/not, a few math functions): a study file cannot run code.
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Mapping

FUNCTIONS = {"sqrt": math.sqrt, "exp": math.exp, "log": math.log, "abs": abs,
             "min": min, "max": max, "radians": math.radians, "degrees": math.degrees,
             "isnan": math.isnan, "sin": math.sin, "cos": math.cos}
CONSTANTS = {"pi": math.pi, "inf": math.inf, "nan": math.nan}
BINARY = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
          ast.Div: operator.truediv, ast.Pow: operator.pow, ast.Mod: operator.mod}
COMPARE = {ast.Lt: operator.lt, ast.LtE: operator.le, ast.Gt: operator.gt,
           ast.GtE: operator.ge, ast.Eq: operator.eq, ast.NotEq: operator.ne}


class ExpressionError(ValueError):
    """The expression is not one this evaluator accepts, or names an unknown value."""


MAX_LENGTH = 1000  # characters of one expression
MAX_DEPTH = 50  # nesting of its syntax tree
MAX_EXPONENT = 1e4  # |b| in a ** b: floats overflow long before, integers never would


def short(text: str) -> str:
    return text if len(text) <= 40 else f"{text[:37]}..."


def parse(text: str) -> ast.Expression:
    if not isinstance(text, str):
        raise ExpressionError(f"{text!r} is not an expression (a number or a string)")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"'{short(text)}' is {len(text)} characters long (at most "
                              f"{MAX_LENGTH})")
    try:
        tree = ast.parse(text, mode="eval")
    except (SyntaxError, RecursionError, MemoryError, ValueError):
        raise ExpressionError(f"'{short(text)}' is not an expression (or nests too deeply)"
                              ) from None
    depth, stack = 0, [(tree, 1)]
    while stack:  # no recursion: a deep tree is refused, not a RecursionError
        node, level = stack.pop()
        depth = max(depth, level)
        if depth > MAX_DEPTH:
            raise ExpressionError(f"'{short(text)}' nests deeper than {MAX_DEPTH}")
        stack.extend((child, level + 1) for child in ast.iter_child_nodes(node))
    for node in ast.walk(tree):
        allowed = (ast.Expression, ast.Constant, ast.Name, ast.Load, ast.BinOp, ast.UnaryOp,
                   ast.USub, ast.UAdd, ast.Not, ast.BoolOp, ast.And, ast.Or, ast.Compare,
                   ast.Call, ast.IfExp, *BINARY, *COMPARE)
        if not isinstance(node, allowed):
            raise ExpressionError(f"'{text}': {type(node).__name__} is not allowed")
        if isinstance(node, ast.Call) and not (isinstance(node.func, ast.Name)
                                               and node.func.id in FUNCTIONS):
            raise ExpressionError(f"'{text}': only {', '.join(FUNCTIONS)} may be called")
        if isinstance(node, ast.Constant) and not isinstance(node.value, int | float):
            raise ExpressionError(f"'{text}': only numbers are allowed")
    return tree


def evaluate(text: str, values: Mapping[str, float]) -> float:
    """The expression's value; comparisons give 1.0 or 0.0."""
    def ev(node):
        match node:
            case ast.Expression():
                return ev(node.body)
            case ast.Constant():
                return float(node.value)  # floats: 9 ** 9 ** 9 overflows, never hangs
            case ast.Name():
                if node.id in values:
                    return values[node.id]
                if node.id in CONSTANTS:
                    return CONSTANTS[node.id]
                raise ExpressionError(f"'{text}': unknown name '{node.id}'")
            case ast.BinOp():
                left, right = ev(node.left), ev(node.right)
                if isinstance(node.op, ast.Pow) and abs(right) > MAX_EXPONENT:
                    raise ExpressionError(f"'{short(text)}': an exponent of {right:g} (at most "
                                          f"{MAX_EXPONENT:g})")
                result = BINARY[type(node.op)](left, right)
                if isinstance(result, complex):  # (-1) ** 0.5: no real number
                    raise ExpressionError(f"'{short(text)}': not a real number")
                return result
            case ast.UnaryOp():
                operand = ev(node.operand)
                return (not operand) if isinstance(node.op, ast.Not) else (
                    -operand if isinstance(node.op, ast.USub) else operand)
            case ast.BoolOp():
                results = [bool(ev(v)) for v in node.values]
                return all(results) if isinstance(node.op, ast.And) else any(results)
            case ast.Compare():
                left = ev(node.left)
                for op, right_node in zip(node.ops, node.comparators, strict=True):
                    right = ev(right_node)
                    if not COMPARE[type(op)](left, right):
                        return False
                    left = right
                return True
            case ast.Call():
                return FUNCTIONS[node.func.id](*(ev(a) for a in node.args))
            case ast.IfExp():
                return ev(node.body) if ev(node.test) else ev(node.orelse)
        raise ExpressionError(f"'{text}': cannot evaluate")  # parse() refused the rest

    try:
        return float(ev(parse(text)))
    except TypeError as error:  # a function given the wrong arguments: min(), max(20)
        raise ExpressionError(f"'{short(text)}': {error}") from None
    except (ZeroDivisionError, OverflowError, ValueError) as error:
        if isinstance(error, ExpressionError):
            raise
        raise ExpressionError(f"'{short(text)}': {error}") from None
