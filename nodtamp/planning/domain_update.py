"""Extending a domain with a recorded demo (``nodtamp add-demo DOMAIN FILE``): validate, segment, make sure
every category it needs has a descriptor field, re-emit ``domain.pddl`` + ``domain.json``.

Nothing is skipped silently: a demo either becomes operators or :func:`add_demo` raises a
``NodTampError`` with the reason (a malformed demo, an object its labels name that is not in its scene, a
skill type ``symbolic.json`` does not relate to a predicate, a category without trained weights). The new
domain is built in a temporary folder beside the domain and moved into place file by file only once it
emitted cleanly, so a failure leaves the domain folder as it was.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from nodtamp.errors import DemoFormatError, NodTampError, UnknownNameError
from nodtamp.planning.domain import JSON_FILE, PDDL_FILE, SymbolicDomain, load_domain
from nodtamp.planning.domain_spec import SPEC_FILE, DomainSpec
from nodtamp.planning.emit import DEFAULT_SYMBOL_THRESHOLD, emit_domain, skill_relation, write_domain
from nodtamp.skills.library import SkillLibrary
from nodtamp.skills.segmentation import Segment, read_demo, segment_demo
from nodtamp.skills.skill import ModelProvider, SkillConfig, default_model_provider

__all__ = ["DomainUpdate", "MissingWeightsError", "add_demo", "train_command"]


def train_command(category: str) -> str:
    """The command that trains and ships the descriptor field of ``category``."""
    return f"nodtamp train-ndf --category {category}"


class MissingWeightsError(NodTampError):
    """A demo needs a descriptor field for a category that has no trained weights."""

    def __init__(self, demo: str, categories: list[str]):
        self.demo, self.categories = demo, categories
        cmds = "; ".join(f"`{train_command(c)}`" for c in categories)
        super().__init__(
            f"demo {demo} needs a descriptor field for {', '.join(repr(c) for c in categories)}, which has no "
            f"trained weights: train it with {cmds} (or rerun `nodtamp add-demo` with --train), then add the "
            f"demo again; the domain was not changed"
        )


@dataclass(frozen=True)
class DomainUpdate:
    """What :func:`add_demo` did: the demo's new skills (labels), the operators and constraint symbols
    the domain gained (names), those whose demos changed, the categories trained on the way and the
    files written."""

    domain_dir: str
    demo: str
    skills: tuple[str, ...]
    added_operators: tuple[str, ...]
    changed_operators: tuple[str, ...]
    added_symbols: tuple[str, ...]
    trained: tuple[str, ...]
    written: tuple[str, ...]
    domain: SymbolicDomain


def _check_demo(path: Path, spec: DomainSpec, horizon: int | None) -> tuple[str, tuple[Segment, ...], list[str]]:
    """Read, validate and segment the demo; every skill type must have a relation. Returns the demo's
    name, segments and the object categories its skills need fields for."""
    demo = read_demo(path)
    npz = str(path.with_suffix(".npz"))
    scene_names = [o.get("name") for o in demo.scene.get("objects", [])] if demo.scene else []
    for k, label in enumerate(demo.skills):
        for obj in label.get("objects", []) or []:
            if obj not in demo.steps.object_names or (scene_names and obj not in scene_names):
                raise DemoFormatError(
                    npz,
                    f"skills[{k}] ({label.get('name')!r}) names object {obj!r}, which is not in the demo's scene "
                    f"(objects: {', '.join(demo.steps.object_names)})",
                )
    segments = segment_demo(demo, horizon, path=npz)
    for seg in segments:
        skill_relation(spec, seg.name, seg.mode, seg.label, npz)
    categories = sorted({demo.clouds[o].category for seg in segments for o in seg.objects})
    return demo.name, segments, categories


def _missing(provider: ModelProvider, categories: list[str]) -> list[str]:
    out = []
    for c in categories:
        try:
            provider(c)
        except UnknownNameError:
            out.append(c)
    return out


def add_demo(
    domain_dir: str | os.PathLike[str],
    demo_path: str | os.PathLike[str],
    *,
    train: Callable[[str], None] | None = None,
    model_provider: ModelProvider | None = None,
    threshold: float = DEFAULT_SYMBOL_THRESHOLD,
) -> DomainUpdate:
    """Add the demo at ``demo_path`` (``.npz`` or ``.json``, the other beside it) to the domain folder and
    re-emit its PDDL domain.

    ``train(category)`` is called for each category the demo needs that has no weights (it must train and
    ship them); without it such a category is a :class:`MissingWeightsError`. ``model_provider`` (default:
    the shipped weights) gives the fields. A demo of the same name replaces the old one.
    """
    domain = Path(domain_dir)
    src = Path(demo_path)
    spec = DomainSpec.load(domain / SPEC_FILE)
    provider = model_provider or default_model_provider
    library_kwargs = {"model_provider": provider}
    name, segments, categories = _check_demo(src, spec, SkillConfig().horizon)
    missing = _missing(provider, categories)
    trained: list[str] = []
    if missing:
        if train is None:
            raise MissingWeightsError(str(src.with_suffix(".npz")), missing)
        for c in missing:
            train(c)
            trained.append(c)
        still = _missing(provider, missing)
        if still:
            raise MissingWeightsError(str(src.with_suffix(".npz")), still)

    before = load_domain(domain) if (domain / JSON_FILE).exists() else None
    stage = Path(tempfile.mkdtemp(prefix=".add-demo-", dir=domain.parent))
    try:
        demos = stage / "demos"
        if (domain / "demos").is_dir():
            shutil.copytree(domain / "demos", demos)
        demos.mkdir(exist_ok=True)
        pair = [src.with_suffix(".npz"), src.with_suffix(".json")]
        for p in pair:
            shutil.copy2(p, demos / p.name)
        shutil.copy2(domain / SPEC_FILE, stage / SPEC_FILE)
        library = SkillLibrary.from_domain(stage, cache_dir=domain / ".cache" / "skills", **library_kwargs)
        new = emit_domain(library, DomainSpec.load(stage / SPEC_FILE), threshold=threshold, directory=str(domain))
        write_domain(new, stage)
        # Everything emitted: move the demo, then the domain files, into place.
        (domain / "demos").mkdir(exist_ok=True)
        written = []
        for p in pair:
            os.replace(demos / p.name, domain / "demos" / p.name)
            written.append(str(domain / "demos" / p.name))
        for f in (PDDL_FILE, JSON_FILE):
            os.replace(stage / f, domain / f)
            written.append(str(domain / f))
    finally:
        shutil.rmtree(stage, ignore_errors=True)

    old_ops = {o.name: o for o in before.operators} if before else {}
    old_syms = {s.name for s in before.symbols} if before else set()
    added = tuple(o.name for o in new.operators if o.name not in old_ops)
    changed = tuple(o.name for o in new.operators if o.name in old_ops and o.labels != old_ops[o.name].labels)
    return DomainUpdate(
        domain_dir=str(domain),
        demo=name,
        skills=tuple(s.label for s in segments),
        added_operators=added,
        changed_operators=changed,
        added_symbols=tuple(s.name for s in new.symbols if s.name not in old_syms),
        trained=tuple(trained),
        written=tuple(written),
        domain=new,
    )
