"""A small PDDL s-expression reader that keeps line numbers (for ``file:line`` errors).

unified-planning's own reader reports positions poorly, so problems (and the condition snippets of a
domain's hand-written ``symbolic.json``) are tokenised here: ``read_sexprs(text, path)`` returns the
top-level expressions as :class:`Sym` (a name, with its line) and :class:`SList` (a parenthesised list,
with the line of its ``(``). Names are lower-cased (PDDL is case-insensitive); ``;`` starts a comment.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from nodtamp.errors import PDDLError

__all__ = ["SExpr", "SList", "Sym", "read_sexprs", "typed_list"]

_TOKEN = re.compile(r"\(|\)|[^\s()]+")


@dataclass(frozen=True)
class Sym:
    """A name (``mug_0``, ``?g``, ``:objects``, ``-``) and the 1-based line it is on."""

    text: str
    line: int

    def __str__(self) -> str:
        return self.text


@dataclass(frozen=True)
class SList:
    """A parenthesised list; ``line`` is where its ``(`` is."""

    items: tuple[SExpr, ...]
    line: int

    def head(self) -> str | None:
        """The first element's text if it is a name (``and``, ``:init``), else None."""
        return self.items[0].text if self.items and isinstance(self.items[0], Sym) else None

    def first_token(self) -> str:
        """A short rendering of the list's start, for error messages."""
        h = self.head()
        return f"({h}" if h is not None else "("

    def __str__(self) -> str:
        return "(" + " ".join(str(i) for i in self.items) + ")"


SExpr = Sym | SList


def read_sexprs(text: str, path: str = "<string>", line_offset: int = 0) -> list[SExpr]:
    """Top-level s-expressions of ``text``. Unbalanced parentheses raise ``PDDLError`` at the offending
    ``)`` or at the ``(`` that is never closed. ``line_offset`` is added to every line (for snippets)."""
    stack: list[tuple[int, list[SExpr]]] = []
    top: list[SExpr] = []
    for lineno, raw in enumerate(text.splitlines(), start=1 + line_offset):
        line = raw.split(";", 1)[0]
        for m in _TOKEN.finditer(line):
            tok = m.group(0)
            if tok == "(":
                stack.append((lineno, []))
            elif tok == ")":
                if not stack:
                    raise PDDLError(path, lineno, ")", "unbalanced parentheses: ')' without a matching '('")
                open_line, items = stack.pop()
                node = SList(tuple(items), open_line)
                (stack[-1][1] if stack else top).append(node)
            else:
                sym = Sym(tok.lower(), lineno)
                (stack[-1][1] if stack else top).append(sym)
    if stack:
        open_line, items = stack[-1]
        first = items[0].text if items and isinstance(items[0], Sym) else ""
        raise PDDLError(path, open_line, f"({first}", "unbalanced parentheses: this '(' is never closed")
    return top


def typed_list(items: Sequence[SExpr], path: str, var: bool) -> list[tuple[str, str, int]]:
    """``a b - t c - u`` -> [(a, t, line), (b, t, line), (c, u, line)]; untyped names get ``object``.
    With ``var`` the names must be ``?x`` variables (returned without the ``?``)."""
    out: list[tuple[str, str, int]] = []
    pending: list[Sym] = []
    i = 0
    while i < len(items):
        it = items[i]
        if not isinstance(it, Sym):
            raise PDDLError(path, it.line, it.first_token(), "expected a name in a typed list")
        if it.text == "-":
            if i + 1 >= len(items) or not isinstance(items[i + 1], Sym) or not pending:
                raise PDDLError(path, it.line, "-", "'-' must sit between names and their type")
            t = items[i + 1]
            assert isinstance(t, Sym)
            out += [(p.text, t.text, p.line) for p in pending]
            pending = []
            i += 2
            continue
        if var and not it.text.startswith("?"):
            raise PDDLError(path, it.line, it.text, "expected a variable ?name")
        if not var and it.text.startswith("?"):
            raise PDDLError(path, it.line, it.text, "expected an object name, not a variable")
        pending.append(it)
        i += 1
    out += [(p.text, "object", p.line) for p in pending]
    return [(n[1:] if var else n, t, line) for n, t, line in out]
