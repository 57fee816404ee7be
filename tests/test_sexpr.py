"""The line-tracking s-expression reader: lines of names and lists, unbalanced parentheses located."""

from __future__ import annotations

import pytest

from nodtamp.errors import PDDLError
from nodtamp.planning.sexpr import SList, Sym, read_sexprs, typed_list

TEXT = """; a comment (with a paren
(define (problem P)
  (:objects a b - mug
            c)
  (:init (handempty)))
"""


def test_names_are_lower_cased_with_their_lines():
    (top,) = read_sexprs(TEXT, "t.pddl")
    assert isinstance(top, SList) and top.line == 2 and top.head() == "define"
    objects = top.items[2]
    assert objects.line == 3 and [str(i) for i in objects.items] == [":objects", "a", "b", "-", "mug", "c"]
    assert objects.items[-1] == Sym("c", 4)
    assert str(top.items[1]) == "(problem p)" and top.items[3].first_token() == "(:init"
    assert typed_list(objects.items[1:], "t.pddl", var=False) == [("a", "mug", 3), ("b", "mug", 3), ("c", "object", 4)]


def test_a_stray_close_is_reported_at_its_line_and_column():
    pattern = r"^t\.pddl:2: unbalanced parentheses: '\)' without a matching '\(' \(column 4\) at '\)'"
    with pytest.raises(PDDLError, match=pattern):
        read_sexprs("(a)\n(b))", "t.pddl")


def test_the_outer_form_left_open_at_the_end():
    with pytest.raises(PDDLError, match=r"^t\.pddl:2: .*this '\(' \(column 1\) is never closed at '\(define'"):
        read_sexprs(TEXT.rstrip()[:-1], "t.pddl")


def test_an_unclosed_form_mid_file_is_reported_where_it_opens_not_at_line_1():
    text = TEXT.replace("(:init (handempty)))", "(:goal (and (on a b)\n  (:init (handempty)))")
    with pytest.raises(PDDLError) as e:
        read_sexprs(text.replace("c)", "c"), "t.pddl")  # (:objects never closed; (:init closes it
    assert (e.value.line, e.value.token) == (3, "(:objects")
    assert "column 3" in str(e.value) and "line 5 starts at column 3" in str(e.value)
    with pytest.raises(PDDLError) as e:
        read_sexprs(text, "t.pddl")  # (:goal (and ... left open: the outer of the two is named
    assert (e.value.line, e.value.token) == (5, "(:goal")


def test_indented_continuations_are_not_suspects():
    text = "(define (x)\n  (:goal (and (a)\n              (b))))\n"
    assert len(read_sexprs(text, "t.pddl")) == 1
    with pytest.raises(PDDLError) as e:
        read_sexprs(text.rstrip()[:-1], "t.pddl")
    assert e.value.line == 1 and e.value.token == "(define"


def test_snippets_carry_their_line_offset_and_no_column():
    pattern = r"^s\.json:12: unbalanced parentheses: this '\(' is never closed at '\(exists'"
    with pytest.raises(PDDLError, match=pattern):
        read_sexprs("(exists (?st - stand) (in ?target ?st)", "s.json", line_offset=11)
    assert read_sexprs("(in ?a ?b)", "s.json", line_offset=4)[0].line == 5
