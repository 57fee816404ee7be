"""Where the benches find the repository's problems and demos: relative to this checkout, never to the
working directory, so ``nodtamp bench ...`` gives the same figures from any folder."""

from __future__ import annotations

from pathlib import Path

from nodtamp.evaluate import problem_path

REPO_ROOT = Path(__file__).resolve().parents[2]
PROBLEMS_DIR = REPO_ROOT / "problems"
DOMAINS_DIR = REPO_ROOT / "domains"
DEMO_DIR = DOMAINS_DIR / "tabletop" / "demos"


def bench_problem(task: str | Path) -> Path:
    """The problem file of a benchmark task name (in this checkout's ``problems/``), or ``task`` itself
    when it is a ``.pddl`` path; see :func:`nodtamp.evaluate.problem_path`."""
    return problem_path(str(task), PROBLEMS_DIR)
