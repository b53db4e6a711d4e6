"""Unit expressions of the cases' scales ("rho0 H^4 (sqrt(g/H))^2 per unit depth") simplified to
one canonical form ("rho0 g H^3 per unit depth"): the one function every axis label, table and
dataset attribute goes through (``simplify_units``).

An expression is a product of symbols (L, U, rho0, g, H, Omega, ...) with integer or half-integer
powers: juxtaposition or ``*`` multiplies, ``/`` divides, ``^`` raises, ``sqrt(...)`` takes the
square root, parentheses group. The simplified form writes the integer powers first, the
half-integer remainder as one ``sqrt(...)``, and a denominator after ``/``.
"""
from __future__ import annotations

import re
from fractions import Fraction

PER_DEPTH = " per unit depth"
_TOKEN = re.compile(r"\s*(sqrt|[A-Za-z_][A-Za-z_0-9]*|\d+(?:\.\d+)?|\^|\*|/|\(|\))")


class UnitSyntaxError(ValueError):
    """An expression ``simplify_units`` cannot read (it is then shown as written)."""


def _tokens(text: str) -> list[str]:
    out, pos = [], 0
    text = text.strip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m:
            raise UnitSyntaxError(f"cannot read {text[pos:]!r}")
        out.append(m.group(1))
        pos = m.end()
    return out


class _Parser:
    """Recursive descent over ``product := power (("*" | "/" | juxtaposition) power)*``,
    ``power := atom ("^" exponent)?``, ``atom := symbol | number | "(" product ")" | sqrt(...)``;
    a term is a dict symbol -> Fraction exponent."""

    def __init__(self, tokens):
        self.t, self.i = tokens, 0

    def peek(self):
        return self.t[self.i] if self.i < len(self.t) else None

    def take(self, expected=None):
        tok = self.peek()
        if tok is None or (expected is not None and tok != expected):
            raise UnitSyntaxError(f"expected {expected or 'more'}, found {tok!r}")
        self.i += 1
        return tok

    def product(self):
        term = self.power()
        while self.peek() not in (None, ")"):
            if self.peek() == "/":
                self.take()
                term = _mul(term, self.power(), -1)
            else:
                if self.peek() == "*":
                    self.take()
                term = _mul(term, self.power(), 1)
        return term

    def power(self):
        base = self.atom()
        if self.peek() == "^":
            self.take()
            if self.peek() == "(":
                self.take()
                num = self.take()
                den = "1"
                if self.peek() == "/":
                    self.take()
                    den = self.take()
                self.take(")")
                exp = Fraction(int(num), int(den))
            else:
                sign = 1
                if self.peek() == "-":
                    self.take()
                    sign = -1
                exp = sign * Fraction(self.take())
            base = {k: v * exp for k, v in base.items()}
        return base

    def atom(self):
        tok = self.take()
        if tok == "sqrt":
            self.take("(")
            inner = self.product()
            self.take(")")
            return {k: v / 2 for k, v in inner.items()}
        if tok == "(":
            inner = self.product()
            self.take(")")
            return inner
        if tok[0].isdigit():
            if Fraction(tok) != 1:
                raise UnitSyntaxError(f"a numeric factor {tok!r} is not a unit")
            return {}
        if tok in ("^", "*", "/", ")"):
            raise UnitSyntaxError(f"unexpected {tok!r}")
        return {tok: Fraction(1)}


def _mul(a: dict, b: dict, sign: int) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = out.get(k, Fraction(0)) + sign * v
    return {k: v for k, v in out.items() if v != 0}


def _monomial(term: dict) -> str:
    """Symbols with positive integer exponents, in a fixed order (density first, then the
    order of appearance), as "rho0 g H^3"."""
    parts = []
    for k, v in term.items():
        parts.append(k if v == 1 else f"{k}^{v}")
    return " ".join(parts)


def _format(term: dict, order: list[str]) -> str:
    if not term:
        return "1"
    keys = sorted(term, key=lambda k: (not k.startswith("rho"), order.index(k) if k in order else len(order)))
    term = {k: term[k] for k in keys}
    whole = {k: (v.numerator // v.denominator if v > 0 else -((-v).numerator // (-v).denominator))
             for k, v in term.items()}
    half = {k: v - whole[k] for k, v in term.items() if v - whole[k] != 0}  # +-1/2
    num = {k: v for k, v in whole.items() if v > 0}
    den = {k: -v for k, v in whole.items() if v < 0}
    root_num = [k for k, v in half.items() if v > 0]
    root_den = [k for k, v in half.items() if v < 0]
    root = ""
    if root_num or root_den:
        inside = " ".join(root_num) or "1"
        if root_den:
            inside = f"{inside}/{' '.join(root_den)}" if len(root_den) == 1 else f"{inside}/({' '.join(root_den)})"
        root = f"sqrt({inside})"
    top = " ".join(p for p in (_monomial(num), root) if p) or "1"
    if not den:
        return top
    bottom = _monomial(den)
    return f"{top}/{bottom}" if len(den) == 1 else f"{top}/({bottom})"


def simplify_units(text: str) -> str:
    """``text`` (a unit expression of case scales, optionally ending in "per unit depth",
    once or repeated) in its simplified form; "1" for a dimensionless one. An expression it cannot
    read comes back unchanged, except that a repeated "per unit depth" is said once.

    >>> simplify_units("L (U/L)")
    'U'
    >>> simplify_units("rho0 H^4 (sqrt(g/H))^2 per unit depth per unit depth")
    'rho0 g H^3 per unit depth'
    """
    text = str(text).strip()
    depth = False
    while text.endswith(PER_DEPTH.strip()):
        depth = True
        text = text[: -len(PER_DEPTH.strip())].strip()
    suffix = PER_DEPTH if depth else ""
    if not text:
        return ("1" + suffix) if depth else ""
    try:
        tokens = _tokens(text)
        parser = _Parser(tokens)
        term = parser.product()
        if parser.peek() is not None:
            raise UnitSyntaxError(f"unexpected {parser.peek()!r}")
    except (UnitSyntaxError, ValueError, ZeroDivisionError):
        return text + suffix
    order = [t for t in tokens if t[0].isalpha() and t != "sqrt"]
    return _format(term, order) + suffix
