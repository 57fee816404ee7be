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
    ``)`` or at the ``(`` that is never closed. ``line_offset`` is added to every line (for snippets).

    A ``(`` left open in the middle of a file is closed by the ``)`` meant for its parent, so at the end
    of the text the outermost form (``(define`` on line 1) is the one left open. To point at the form that
    really lacks its ``)``, the reader notes the first ``(`` still open when a later line starts at its
    column or left of it (a sibling or an outer form begins: ``(:init`` under an unclosed ``(:objects``);
    if the text ends unbalanced, that ``(`` is reported (line and column), else the innermost open one.
    """
    stack: list[tuple[int, int, list[SExpr]]] = []  # (line, column, items) of each open '('
    top: list[SExpr] = []
    suspect: tuple[int, int, list[SExpr], int, int] | None = None  # open '(' and the line/column that dedented
    for lineno, raw in enumerate(text.splitlines(), start=1 + line_offset):
        line = raw.split(";", 1)[0]
        for k, m in enumerate(_TOKEN.finditer(line)):
            tok = m.group(0)
            col = m.start() + 1
            if k == 0 and suspect is None:
                # The first open '(' (outermost first) from an earlier line that this line does not indent past.
                for open_line, open_col, items in stack:
                    if open_line < lineno and col <= open_col:
                        suspect = (open_line, open_col, items, lineno, col)
                        break
            if tok == "(":
                stack.append((lineno, col, []))
            elif tok == ")":
                if not stack:
                    raise PDDLError(
                        path, lineno, ")", "unbalanced parentheses: ')' without a matching '('" + _at(col, line_offset)
                    )
                open_line, _, items = stack.pop()
                node = SList(tuple(items), open_line)
                (stack[-1][2] if stack else top).append(node)
            else:
                sym = Sym(tok.lower(), lineno)
                (stack[-1][2] if stack else top).append(sym)
    if stack:
        if suspect is not None:
            open_line, open_col, items, at_line, at_col = suspect
            why = (
                f"; line {at_line} starts at column {at_col} while it is open"
                if not line_offset
                else f"; line {at_line} starts left of it while it is open"
            )
        else:
            open_line, open_col, items = stack[-1]
            why = ""
        first = items[0].text if items and isinstance(items[0], Sym) else ""
        raise PDDLError(
            path,
            open_line,
            f"({first}",
            "unbalanced parentheses: this '('" + _at(open_col, line_offset) + " is never closed" + why,
        )
    return top


def _at(col: int, line_offset: int) -> str:
    """`` (column 7)`` for a whole file; nothing for a snippet (its columns are not the file's)."""
    return "" if line_offset else f" (column {col})"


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
