"""The hand-written symbolic part of a domain: ``<domain>/symbolic.json`` -> :class:`DomainSpec`.

``symbolic.json`` (see ``domains/tabletop/README.md``) names the relation each skill type adds and the
extra preconditions; a user adding a demo of a new skill type edits only that file. Emission
(``nodtamp.planning.emit``) combines it with the skill library into a ``SymbolicDomain``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nodtamp.errors import InvalidInputError, PDDLError, UnknownNameError

__all__ = ["SPEC_FILE", "SPEC_FORMAT_VERSION", "DomainSpec", "ExtraPrecondition"]

SPEC_FORMAT_VERSION = 1
SPEC_FILE = "symbolic.json"


@dataclass(frozen=True)
class ExtraPrecondition:
    """A hand-written precondition added to every operator it matches.

    skill: skill type (``hang``) or ``"*"``; categories: role -> category the operator must have
    (roles ``obj`` for hand-object, ``held`` / ``target`` for object-object); condition: PDDL text over
    ``?obj`` / ``?held`` / ``?target`` / ``?g`` and the domain's predicates; line: where it is in the
    spec file (for errors); reason: why (documentation only).
    """

    skill: str
    categories: tuple[tuple[str, str], ...]
    condition: str
    line: int | None = None
    reason: str = ""

    def matches(self, skill: str, roles: Mapping[str, str]) -> bool:
        if self.skill not in ("*", skill):
            return False
        return all(roles.get(r) == c for r, c in self.categories)


@dataclass(frozen=True)
class DomainSpec:
    """The hand-written symbolic part of a domain (``<domain>/symbolic.json``).

    name: PDDL domain name (the writer appends ``-domain``); supertype: the PDDL type every object
    category sits under; grasp_supertype: the type of the grasp-symbol types (``<category>-grasp``);
    relations: skill type -> predicate it adds (``holding`` for hand-object skills; a binary relation such
    as ``in`` / ``on`` for object-object ones); preconditions: extra preconditions; categories: object
    categories declared even without a demo (e.g. obstacles); path: the file it was read from.
    """

    name: str
    supertype: str = "item"
    grasp_supertype: str = "grasp"
    relations: tuple[tuple[str, str], ...] = ()
    preconditions: tuple[ExtraPrecondition, ...] = ()
    categories: tuple[str, ...] = ()
    path: str = ""

    def relation(self, skill: str) -> str:
        """The predicate a skill type adds; an unknown type names the file to edit."""
        for k, v in self.relations:
            if k == skill:
                return v
        where = self.path or SPEC_FILE
        raise UnknownNameError(
            f"skill type in {where} 'relations' (add it there)", skill, [k for k, _ in self.relations]
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> DomainSpec:
        """Read and validate ``symbolic.json``."""
        p = Path(path)
        if p.is_dir():
            p = p / SPEC_FILE
        if not p.exists():
            raise InvalidInputError("domain spec", f"{p} missing", f"a {SPEC_FILE} (see domains/tabletop/README.md)")
        text = p.read_text()
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise PDDLError(str(p), e.lineno, None, f"invalid JSON: {e.msg}") from None
        return cls.from_dict(d, path=str(p), text=text)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], path: str = "", text: str = "") -> DomainSpec:
        def need(key: str, kind: type) -> Any:
            if key not in d or not isinstance(d[key], kind):
                raise InvalidInputError(f"{path or 'domain spec'} key {key!r}", d.get(key), f"a {kind.__name__}")
            return d[key]

        version = d.get("format_version", SPEC_FORMAT_VERSION)
        if version != SPEC_FORMAT_VERSION:
            raise InvalidInputError(f"{path} format_version", version, str(SPEC_FORMAT_VERSION))
        relations = need("relations", dict)
        for skill, rel in relations.items():
            if not isinstance(rel, str) or not rel:
                raise InvalidInputError(f"{path} relation of {skill!r}", rel, "a predicate name")
        extras = []
        for i, e in enumerate(d.get("preconditions", [])):
            if not isinstance(e, Mapping) or not isinstance(e.get("condition"), str):
                raise InvalidInputError(f"{path} preconditions[{i}]", e, "an object with a 'condition' string")
            cats = e.get("categories", {})
            if not isinstance(cats, Mapping):
                raise InvalidInputError(f"{path} preconditions[{i}].categories", cats, "role -> category")
            bad = [r for r in cats if r not in ("obj", "held", "target")]
            if bad:
                raise UnknownNameError(
                    f"role in {path} preconditions[{i}].categories", bad[0], ["held", "obj", "target"]
                )
            extras.append(
                ExtraPrecondition(
                    skill=str(e.get("skill", "*")),
                    categories=tuple(sorted((str(k), str(v)) for k, v in cats.items())),
                    condition=e["condition"],
                    line=_line_of(text, e["condition"]),
                    reason=str(e.get("reason", "")),
                )
            )
        return cls(
            name=str(need("name", str)),
            supertype=str(d.get("supertype", "item")),
            grasp_supertype=str(d.get("grasp_supertype", "grasp")),
            relations=tuple((str(k), str(v)) for k, v in relations.items()),
            preconditions=tuple(extras),
            categories=tuple(str(c) for c in d.get("categories", [])),
            path=path,
        )


def _line_of(text: str, snippet: str) -> int | None:
    """1-based line of a JSON string value in ``text`` (its first occurrence), None if not found."""
    needle = json.dumps(snippet)
    i = text.find(needle)
    return None if i < 0 else text.count("\n", 0, i) + 1
