"""The spec's expression language and its vocabulary, below both the structure
(spec_model) and the semantics (spec): :class:`SpecError`, the reserved names, the
whitelisted expression parser (never ``eval``) and the small field checks both use.
"""
from __future__ import annotations

import ast
import io
import keyword
import math
import re
import tokenize
import warnings
from typing import Any, Mapping

import sympy as sp


def one_line(text: str) -> str:
    """text with every unprintable character (newline, tab, ...) as its escape: the user's
    key names end up in field paths, and an error stays one line."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


class SpecError(ValueError):
    """A problem with the user's vehicle spec, located by a field path (always one line)."""

    def __init__(self, path: str, message: str):
        path, message = one_line(str(path)), one_line(str(message))
        super().__init__(f"{path}: {message}")
        self.path = path
        self.message = message


#: functions allowed in expressions, mapped to their SymPy counterparts
FUNCTIONS = {
    "sin": sp.sin, "cos": sp.cos, "tan": sp.tan,
    "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh,
    "exp": sp.exp, "log": sp.log, "sqrt": sp.sqrt,
}
CONSTANTS = {"pi": sp.pi}

C_KEYWORDS = frozenset("""
auto break case char const continue default do double else enum extern float for goto if
inline int long register restrict return short signed sizeof static struct switch typedef
union unsigned void volatile while _Alignas _Alignof _Atomic _Bool _Complex _Generic
_Imaginary _Noreturn _Static_assert _Thread_local bool true false NULL main
""".split())
# Names of states, inputs and parameters are the user's: any identifier but the expression
# language's own words (FUNCTIONS, CONSTANTS) and YAML/Python's literals.  SymPy never reads
# user text (no sympify), so 'I', 'E', 'beta', 'gamma', 'Q', ... are plain symbols, and a
# Python keyword ('lambda', 'in', ...) is carried through the ast parser under an alias.
LITERALS = frozenset({"True", "False", "None"})
_KEYWORD_ALIAS = "\u03ba_"   # a Greek kappa: no ASCII identifier of the spec starts with it

NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")
IDENT_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


# --------------------------------------------------------------------------- expressions
_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}


def parse_expression(text: Any, symbols: Mapping[str, sp.Expr], path: str) -> sp.Expr:
    """Parse one user expression through an AST whitelist (never eval).

    Allowed: numbers, names in ``symbols``, ``pi``, ``+ - * / **``, unary +/-,
    parentheses and calls of the functions in :data:`FUNCTIONS` with one argument.
    Decimal literals become exact rationals (0.2 -> 1/5).
    """
    if isinstance(text, bool):
        raise SpecError(path, "expected a number or an expression, got a boolean")
    if isinstance(text, (int, float)):
        return _number(text, path)
    if not isinstance(text, str):
        raise SpecError(path, f"expected a number or an expression, got {type(text).__name__}")
    if len(text) > 10000:
        raise SpecError(path, "expression is too long")
    try:
        with warnings.catch_warnings():   # e.g. "invalid decimal literal": we report our own line
            warnings.simplefilter("ignore")
            tree = ast.parse(_alias_keywords(text.strip(), symbols), mode="eval")
    except SyntaxError as exc:
        raise SpecError(path, f"invalid expression {text.strip()!r} ({exc.msg})") from None
    except (ValueError, RecursionError, MemoryError):
        raise SpecError(path, f"invalid expression {text.strip()!r}") from None
    try:
        return _convert(tree.body, symbols, path, text)
    except RecursionError:
        raise SpecError(path, "expression is nested too deeply") from None


def _alias_keywords(text: str, symbols: Mapping[str, sp.Expr]) -> str:
    """``text`` with each Python keyword that names a symbol (a state called ``lambda``)
    replaced by its alias, so that ast reads it as a name (:func:`_convert` maps it back)."""
    if not any(k in text for k in keyword.kwlist if k not in LITERALS and k in symbols):
        return text
    try:
        toks = list(tokenize.generate_tokens(io.StringIO(text).readline))
    except (tokenize.TokenError, SyntaxError):
        return text                      # ast reports the problem
    out = [(t.type, _KEYWORD_ALIAS + t.string if t.type == tokenize.NAME
            and keyword.iskeyword(t.string) and t.string in symbols else t.string) for t in toks]
    return tokenize.untokenize(out)


def _number(value: Any, path: str) -> sp.Expr:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(path, f"expected a number, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise SpecError(path, f"number must be finite, got {value!r}")
    if isinstance(value, int):
        if abs(value) > 10**15:
            raise SpecError(path, f"number {value} is out of range")
        return sp.Integer(value)
    return sp.Rational(repr(value))


def _convert(node: ast.AST, symbols: Mapping[str, sp.Expr], path: str, text: str) -> sp.Expr:
    if isinstance(node, ast.Constant):
        if isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            return _number(node.value, path)
        raise SpecError(path, f"literal {node.value!r} is not allowed in an expression")
    if isinstance(node, ast.Name):
        name = node.id[len(_KEYWORD_ALIAS):] if node.id.startswith(_KEYWORD_ALIAS) else node.id
        if name in symbols:
            return symbols[name]
        if node.id in CONSTANTS:
            return CONSTANTS[node.id]
        if node.id in FUNCTIONS:
            raise SpecError(path, f"function '{node.id}' must be called with one argument")
        raise SpecError(path, f"unknown symbol '{node.id}'")
    if isinstance(node, ast.BinOp):
        op = _BINOPS.get(type(node.op))
        if op is None:
            sym = {ast.BitXor: "^", ast.Mod: "%", ast.FloorDiv: "//", ast.MatMult: "@"}.get(type(node.op), type(node.op).__name__)
            hint = " (use ** for powers)" if sym == "^" else ""
            raise SpecError(path, f"operator '{sym}' is not allowed{hint}")
        left = _convert(node.left, symbols, path, text)
        right = _convert(node.right, symbols, path, text)
        if op == "+":
            return left + right
        if op == "-":
            return left - right
        if op == "*":
            return left * right
        if op == "/":
            if right == 0:
                raise SpecError(path, "division by zero")
            return left / right
        if right.is_number and abs(float(right)) > 64:
            raise SpecError(path, "exponent is too large (at most 64)")
        return left ** right
    if isinstance(node, ast.UnaryOp):
        if isinstance(node.op, ast.USub):
            return -_convert(node.operand, symbols, path, text)
        if isinstance(node.op, ast.UAdd):
            return _convert(node.operand, symbols, path, text)
        raise SpecError(path, f"operator '{type(node.op).__name__}' is not allowed")
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name):
            _convert(node.func, symbols, path, text)   # names the offending part, e.g. '.system'
            raise SpecError(path, f"only the functions {', '.join(FUNCTIONS)} may be called")
        fname = node.func.id
        if fname not in FUNCTIONS:
            raise SpecError(path, f"unknown function '{fname}' (allowed: {', '.join(FUNCTIONS)})")
        if node.keywords or len(node.args) != 1 or isinstance(node.args[0], ast.Starred):
            raise SpecError(path, f"function '{fname}' takes exactly one argument")
        return FUNCTIONS[fname](_convert(node.args[0], symbols, path, text))
    if isinstance(node, ast.Attribute):
        _convert(node.value, symbols, path, text)     # report e.g. __import__ before the attribute
        raise SpecError(path, f"attribute access '.{node.attr}' is not allowed")
    if isinstance(node, ast.Subscript):
        raise SpecError(path, "subscripts are not allowed")
    if isinstance(node, ast.Lambda):
        raise SpecError(path, "lambda is not allowed")
    raise SpecError(path, f"'{type(node).__name__}' is not allowed in an expression")


# --------------------------------------------------------------------------- fields
def _typename(value: Any) -> str:
    return {type(None): "nothing", dict: "a mapping", list: "a list", str: "a string",
            bool: "a boolean", int: "an integer", float: "a number"}.get(type(value), type(value).__name__)


def _float(value: Any, path: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(path, f"expected a number, got {_typename(value)}")
    f = float(value)
    if not math.isfinite(f):
        raise SpecError(path, f"must be finite, got {value!r}")
    if positive and f <= 0:
        raise SpecError(path, f"must be > 0, got {value!r}")
    return f


def _names(value: Any, path: str) -> tuple:
    if not isinstance(value, list) or not value:
        raise SpecError(path, f"expected a non-empty list of names, got {_typename(value)}")
    seen = []
    for i, n in enumerate(value):
        _identifier(n, f"{path}[{i}]")
        if n in seen:
            raise SpecError(f"{path}[{i}]", f"duplicate name '{n}'")
        seen.append(n)
    return tuple(seen)


def _identifier(n: Any, path: str) -> str:
    if not isinstance(n, str) or not IDENT_RE.match(n) or len(n) > 64:
        raise SpecError(path, f"{n!r} is not an identifier ([A-Za-z_][A-Za-z0-9_]*)")
    if n in FUNCTIONS or n in CONSTANTS:
        raise SpecError(path, f"'{n}' is reserved: it is a word of the expression language "
                              f"({', '.join([*FUNCTIONS, *CONSTANTS])})")
    if n in LITERALS:
        raise SpecError(path, f"'{n}' is reserved: YAML and the expression language read it "
                              "as a literal")
    return n


def _comma_split_hint(entries: list) -> str:
    """If a YAML flow list split an expression at a comma inside parentheses (an unquoted
    ``atan2(phi, l)`` becomes 'atan2(phi' and 'l)'), say so and show the quoted form."""
    for i, e in enumerate(entries):
        if isinstance(e, str) and e.count("(") > e.count(")"):
            parts = [e]
            for nxt in entries[i + 1:]:
                parts.append(str(nxt))
                joined = ", ".join(parts)
                if joined.count("(") <= joined.count(")"):
                    return (f" (entry {i} {e!r} looks like an expression split at a comma by YAML: "
                            f"quote it, \"{joined}\")")
            return f" (entry {i} {e!r} has an unclosed parenthesis)"
    return ""
