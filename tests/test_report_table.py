"""nodtamp.report_table: the README's success table and the Markdown block it is written into."""

from __future__ import annotations

import json

import pytest

from nodtamp.errors import InvalidInputError
from nodtamp.report_table import _ordered_methods, update_results_block


def test_readme_results_block_is_rewritten(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("# nodtamp\n\n<!-- results:start -->\nold table\n<!-- results:end -->\n\nmore text\n")
    figures = {"success": {"MugPicking": {"ours": 0.85, "ours-paper": 0.5}, "custom.pddl": {"ours": 1.0}},
               "trials": {"MugPicking": {"ours": 20, "ours-paper": 20}, "custom.pddl": {"ours": 4}}}
    (tmp_path / "results.json").write_text(json.dumps(figures))
    update_results_block(readme, tmp_path / "results.json")
    text = readme.read_text()
    assert "old table" not in text and text.startswith("# nodtamp\n\n<!-- results:start -->\n`nodtamp eval`")
    assert text.endswith("<!-- results:end -->\n\nmore text\n")
    assert "| method | MugPicking |" in text
    assert (
        "| ours | 17/20 [0.64, 0.95] |\n| *paper: NOD-TAMP, Table 2* | 0.85 |\n| ours-paper | 10/20 [0.30, 0.70] |"
        in text
    )
    assert "- `custom`: ours 4/4 [0.51, 1.00]" in text
    assert update_results_block(readme, figures).read_text() == text  # the same figures: the same file
    with pytest.raises(InvalidInputError, match="results:start"):
        update_results_block(tmp_path / "results.json", figures)


def test_methods_keep_the_papers_order_with_their_variants_beside_them():
    assert _ordered_methods({"ours replan3", "ours", "ours-paper", "mine"}) == ["ours-paper", "ours", "ours replan3"]
    assert _ordered_methods({"o-sr", "ndf+", "ours"}) == ["ndf+", "o-sr", "ours"]
