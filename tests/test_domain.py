"""The emitted symbolic domain: loading domain.json, lookups, the demos a grounded action may bind."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.planning.domain import candidate_labels, load_domain
from nodtamp.planning.skeleton import GroundAction

ROOT = Path(__file__).resolve().parents[1]
DOMAIN_DIR = ROOT / "domains" / "tabletop"


def test_candidate_labels(domain):
    handle = domain.symbol_of("mug_handle_pick", "eff")
    rim = domain.symbol_of("mug_rim_pick", "eff")
    assert candidate_labels(domain, GroundAction("pick-mug", "pick", ("m",), (handle,))) == ("mug_handle_pick",)
    assert candidate_labels(domain, GroundAction("pick-mug", "pick", ("m",), (rim,))) == ("mug_rim_pick",)
    both = candidate_labels(domain, GroundAction("pick-mug", "pick", ("m",), (rim,)), use_symbols=False)
    assert both == ("mug_handle_pick", "mug_rim_pick")
    act = GroundAction("insert-mug-cabinet", "insert", ("m", "c"), (handle,))
    assert candidate_labels(domain, act) == ("mug_cabinet_insert",)
    assert domain.candidates("insert-mug-cabinet", rim) == ()


def test_lookups_name_the_valid_choices(domain):
    handle = domain.symbol_of("mug_handle_pick", "eff")
    assert domain.symbol(handle).members[0] == ("mug_handle_pick", "eff", 0)
    with pytest.raises(UnknownNameError, match=r"unknown constraint symbol 'g_cup_0'.*'g_mug_0'"):
        domain.symbol("g_cup_0")
    with pytest.raises(UnknownNameError, match=r"mug_handle_pick\.eff\[0\]"):
        domain.symbol_of("mug_handle_pick", "eff", 3)
    with pytest.raises(UnknownNameError, match="unknown predicate 'inside'"):
        domain.predicate("inside")
    assert domain.predicate("in") == (("o", "item"), ("t", "item"))
    assert domain.parent("mug") == "item" and domain.parent("cup") is None
    assert domain.is_subtype("mug", "object") and "mug-grasp" in domain.type_names


def test_a_folder_without_an_emitted_domain_says_how_to_make_one(tmp_path):
    with pytest.raises(InvalidInputError, match="nodtamp emit-domain"):
        load_domain(tmp_path)


def test_the_domain_module_needs_neither_emission_nor_unified_planning():
    """domain.py is the light, read-only side: emission and the unified-planning bridge import it, not the
    other way round (an import inside a function counts too)."""
    tree = ast.parse((ROOT / "nodtamp" / "planning" / "domain.py").read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module)
        elif isinstance(node, ast.Import):
            imported.update(a.name for a in node.names)
    assert not {
        m for m in imported if m.startswith(("nodtamp.planning.up", "nodtamp.planning.emit", "unified_planning"))
    }
    assert not {m for m in imported if m.startswith(("nodtamp.tasks", "nodtamp.shapes"))}
