"""Statistics of trial lines for ``nodtamp report``: results cells by seed split with 95 % Wilson score
intervals, layout rejection rates, correction use, the TableClearHard pairing and compatibility table.

A results cell (one task and method, or one noise level) counts the trials of one seed split: the report
seeds where the folder has any, else the development seeds; trials of the other split are left out of its
figure and counted in :attr:`Cell.left_out`, never pooled (see ``nodtamp.evaluate`` for the protocol).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from nodtamp.errors import InvalidInputError

__all__ = [
    "Z95",
    "Cell",
    "cell_of",
    "corrections_use",
    "first_binding",
    "heatmap_table",
    "layout_rejection",
    "pairing",
    "row_split",
    "seed_ranges",
    "wilson_interval",
]

#: The standard normal quantile of a two-sided 95 % interval.
Z95 = 1.959963984540054
LAYOUT_CHECKS = ("footprint", "reach", "approach", "other")


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval ``(lo, hi)`` of a success rate ``successes / trials`` (default 95 %)."""
    if trials < 1 or not 0 <= successes <= trials:
        raise InvalidInputError("successes/trials", (successes, trials), "0 <= successes <= trials, trials >= 1")
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def row_split(row: Mapping[str, Any]) -> str:
    """The seed split of a trial line (``dev`` / ``report``): its ``split`` field, or for lines written
    before the field existed, the block its seed falls in."""
    if row.get("split"):
        return str(row["split"])
    from nodtamp.evaluate import seed_split

    return seed_split(int(row["seed"]))


@dataclass(frozen=True)
class Cell:
    """The trials one results figure counts: ``successes`` of ``trials``, all of seed split ``split``
    (``report`` or ``dev``), ``seeds`` in order; ``left_out``: split -> trials of the folder's other split
    in this cell, not counted."""

    successes: int
    trials: int
    split: str
    seeds: tuple[int, ...]
    left_out: Mapping[str, int]

    @property
    def rate(self) -> float:
        return self.successes / self.trials

    @property
    def ci95(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.trials)

    def text(self) -> str:
        """``0.75 (15/20 report) [0.53, 0.89]``; a cell with trials left out says so."""
        lo, hi = self.ci95
        extra = "".join(f"; +{n} {s} not pooled" for s, n in sorted(self.left_out.items()))
        return f"{self.rate:.2f} ({self.successes}/{self.trials} {self.split}{extra}) [{lo:.2f}, {hi:.2f}]"


def cell_of(rows: Iterable[Mapping[str, Any]]) -> Cell | None:
    """The :class:`Cell` of a cell's trial lines: the report-seed trials if there are any, else the
    development ones (None without lines)."""
    by_split: dict[str, list[Mapping[str, Any]]] = defaultdict(list)
    for r in rows:
        by_split[row_split(r)].append(r)
    if not by_split:
        return None
    split = "report" if "report" in by_split else "dev"
    mine = sorted(by_split[split], key=lambda r: int(r["seed"]))
    left = {s: len(v) for s, v in by_split.items() if s != split}
    return Cell(sum(bool(r["success"]) for r in mine), len(mine), split, tuple(int(r["seed"]) for r in mine), left)


def seed_ranges(seeds: Iterable[int]) -> str:
    """``0-19, 100-107``: sorted seeds as runs of consecutive ones."""
    s = sorted(set(int(x) for x in seeds))
    runs: list[list[int]] = []
    for x in s:
        if runs and x == runs[-1][1] + 1:
            runs[-1][1] = x
        else:
            runs.append([x, x])
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs)


def layout_rejection(rows: Iterable[Mapping[str, Any]]) -> dict[str, dict[str, float]]:
    """task -> ``{"scenes": seeds, "layouts": layouts drawn, <check>: fraction of the drawn layouts that
    check rejected}`` from the trials' ``layout_rejections`` (one scene per task and seed: a seed's layout
    is the same for every method and noise level; trials drawn under another layout filter, ``--layouts
    reach``, are left out)."""
    scenes: dict[tuple[str, int], Mapping[str, Any]] = {}
    for r in rows:
        lr = r.get("layout_rejections")
        if r.get("layouts", "all") not in (None, "all"):  # drawn with a check waived: another scene
            continue
        if lr and lr.get("tries"):
            scenes.setdefault((str(r["task"]), int(r["seed"])), lr)
    out: dict[str, dict[str, float]] = {}
    for task in sorted({t for t, _ in scenes}):
        mine = [lr for (t, _), lr in scenes.items() if t == task]
        tries = sum(int(lr["tries"]) for lr in mine)
        out[task] = {"scenes": len(mine), "layouts": tries}
        out[task].update({c: sum(int(lr.get(c, 0)) for lr in mine) / tries for c in LAYOUT_CHECKS})
    return out


def first_binding(messages: list[str]) -> dict[str, str]:
    """``{action: demo label}`` of the first ``binding:`` message of a trial, e.g.
    ``{"pick mug_0": "mug_handle_pick", "insert mug_0 cabinet": "mug_cabinet_insert"}``."""
    for m in messages:
        if m.startswith("binding: "):
            body = m[len("binding: ") :].rsplit(" (cost", 1)[0]
            out = {}
            for part in body.split(", "):
                action, _, label = part.partition(" <- ")
                out[action.strip()] = label.strip()
            return out
    return {}


def pairing(rows: list[dict[str, Any]]) -> dict[str, tuple[int, int]]:
    """method -> (trials whose first binding picks the cabinet's mug by the handle and the bin's by the
    rim, TableClearHard trials with a binding)."""
    out: dict[str, list[bool]] = defaultdict(list)
    for r in rows:
        if r["task"] != "TableClearHard" or float(r.get("noise_cm", 0.0)) != 0.0:
            continue
        b = first_binding(r.get("messages", []))
        if not b:
            continue
        grasp = {a.split()[1]: lab for a, lab in b.items() if a.startswith("pick ")}
        ok = True
        for a in b:
            words = a.split()
            if len(words) == 3 and words[2] == "cabinet":
                ok &= "handle" in grasp.get(words[1], "")
            elif len(words) == 3 and words[2] == "bin":
                ok &= "rim" in grasp.get(words[1], "")
        out[r["method"]].append(ok)
    return {m: (sum(v), len(v)) for m, v in out.items()}


def corrections_use(rows: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """task -> method -> correction -> ``{"fired": f, "taken": f, "skills": n}``: the fraction of the
    planned skills (steps of trials without noise whose lines carry ``corrections_used``) on which each
    correction fired and was taken. ``in_hand_registration`` runs at execution, in closed loop: it fired on
    each executed pick that carries an ``in_hand`` fit (``effect_checks``) and was taken where the fit
    retargeted the placement after it; ``placed_target_registration`` likewise on each executed placement
    that carries a ``placed_target`` fit. ``grasp_check`` also has ``picks`` (the pick skills) and
    ``taken_on_picks`` (the fraction of them on which its grasp was taken)."""
    counts: dict[tuple[str, str], dict[str, list[int]]] = defaultdict(lambda: defaultdict(lambda: [0, 0]))
    skills: dict[tuple[str, str], int] = defaultdict(int)
    picks: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0])  # picks, grasp check taken on them
    for r in rows:
        if float(r.get("noise_cm", 0.0)) != 0.0 or not r.get("corrections_used"):
            continue
        key = (str(r["task"]), str(r["method"]))
        for step in r["corrections_used"]:
            skills[key] += 1
            if str(step.get("action", "")).startswith("pick "):
                picks[key][0] += 1
                picks[key][1] += bool(step.get("corrections", {}).get("grasp_check", {}).get("taken"))
            for name, use in step.get("corrections", {}).items():
                c = counts[key][name]
                c[0] += bool(use.get("fired"))
                c[1] += bool(use.get("taken"))
        for entry_key, name in (("in_hand", "in_hand_registration"), ("placed_target", "placed_target_registration")):
            fits = [e[entry_key] for e in r.get("effect_checks") or [] if entry_key in e]
            if fits:
                c = counts[key][name]
                c[0] += len(fits)
                c[1] += sum(1 for f in fits if f.get("retargeted"))
    out: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for (task, method), n in skills.items():
        out.setdefault(task, {})[method] = {
            name: {"fired": fired / n, "taken": taken / n, "skills": n}
            for name, (fired, taken) in sorted(counts[(task, method)].items())
        }
        n_picks, taken_on_picks = picks[(task, method)]
        if "grasp_check" in out[task][method] and n_picks:
            out[task][method]["grasp_check"].update(picks=n_picks, taken_on_picks=taken_on_picks / n_picks)
    return out


def heatmap_table(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The TableClearHard trials' cost tables merged into one matrix: every pick demo seen (rows) x every
    place/insert demo seen (columns), each cell the feature distance of the column's grasp to the row's
    (NaN where no trial compared them). o-sr / nsc trials list every demo of a step, so they fill it."""
    cells: dict[tuple[str, str], float] = {}
    for r in rows:
        if r["task"] != "TableClearHard":
            continue
        for t in r.get("cost_tables", []):
            for i, a in enumerate(t["rows"]):
                for j, b in enumerate(t["cols"]):
                    cells[(a, b)] = float(t["costs"][i][j])
    if not cells:
        return None
    rows_l = sorted({a for a, _ in cells})
    cols_l = sorted({b for _, b in cells})
    costs = [[cells.get((a, b), float("nan")) for b in cols_l] for a in rows_l]
    return {"rows": rows_l, "cols": cols_l, "costs": costs}
