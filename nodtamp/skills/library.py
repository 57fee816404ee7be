"""``SkillLibrary``: the skills of a domain's demos, with their NDF features cached on disk.

The cache holds one ``<demo>.<key>.npz`` per demo in ``cache_dir`` (default ``<domain>/.cache/skills``,
which gets its own ``.gitignore``). The key hashes the demo's bytes (``.npz`` + ``.json``), the
extraction settings and the sha256 of every NDF model the demo's features use (architecture + weights),
so editing or re-recording a demo, changing a setting or retraining a category recomputes the features;
older entries of the same demo are removed when a new one is written.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from nodtamp.errors import DemoFormatError, UnknownNameError
from nodtamp.skills.modes import HAND_OBJECT
from nodtamp.skills.segmentation import Segment, read_demo, segment_demo
from nodtamp.skills.skill import (
    ModelProvider,
    Skill,
    SkillConfig,
    build_skill,
    compute_arrays,
    default_model_provider,
    model_fingerprint,
    resolve_model,
)

__all__ = ["SkillLibrary"]

log = logging.getLogger(__name__)
CACHE_VERSION = 1


class SkillLibrary:
    """Skills extracted from demos, grouped by skill type.

    Args:
        model_provider: category -> trained ``NDFModel`` (default ``nodtamp.ndf.load_model``).
        config: extraction settings (``SkillConfig``).
        cache_dir: where features are cached; None disables the cache.
        strict: when False, a demo that needs an NDF category without trained weights is skipped (listed
            in ``skipped``) instead of raising ``UnknownNameError``.

    ``stats`` counts cache ``hits`` / ``misses`` (demos whose features were read / computed).
    """

    def __init__(
        self,
        *,
        model_provider: ModelProvider | None = None,
        config: SkillConfig | None = None,
        cache_dir: str | os.PathLike[str] | None = None,
        strict: bool = True,
    ):
        self.model_provider = model_provider or default_model_provider
        self.config = config or SkillConfig()
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self.strict = strict
        self.skills: list[Skill] = []
        self.demos: dict[str, Path] = {}
        self.skipped: dict[str, str] = {}
        self.stats = {"hits": 0, "misses": 0}
        self._fingerprints: dict[str, str] = {}

    @classmethod
    def from_domain(
        cls,
        domain_dir: str | os.PathLike[str],
        *,
        cache_dir: str | os.PathLike[str] | None = None,
        use_cache: bool = True,
        **kwargs,
    ) -> SkillLibrary:
        """Every demo in ``<domain_dir>/demos`` (``<name>.npz`` + ``<name>.json``), in name order."""
        domain = Path(domain_dir)
        demo_dir = domain / "demos"
        if not demo_dir.is_dir():
            raise DemoFormatError(str(demo_dir), "no demos folder in the domain")
        if use_cache and cache_dir is None:
            cache_dir = domain / ".cache" / "skills"
        lib = cls(cache_dir=cache_dir if use_cache else None, **kwargs)
        paths = sorted(demo_dir.glob("*.json"))
        if not paths:
            raise DemoFormatError(str(demo_dir), "no demo files (<name>.npz + <name>.json)")
        for p in paths:
            lib.add_demo(p)
        return lib

    # ------------------------------------------------------------------------------------------- building

    def add_demo(self, path: str | os.PathLike[str]) -> tuple[Skill, ...]:
        """Segment the demo at ``path`` (``.npz`` or ``.json``), extract (or read cached) features, add its
        skills; returns them. Re-adding a demo of the same name replaces its skills."""
        path = Path(path)
        demo = read_demo(path)
        npz, js = path.with_suffix(".npz"), path.with_suffix(".json")
        segments = segment_demo(demo, self.config.horizon, path=str(npz))
        try:
            categories = sorted({demo.clouds[o].category for seg in segments for o in seg.objects})
            fingerprints = {c: self._fingerprint(c, demo.name) for c in categories}
        except UnknownNameError as e:
            if self.strict:
                raise
            self.skipped[demo.name] = str(e)
            log.warning("skipping demo %s: %s", demo.name, e)
            return ()
        key = self._key(npz, js, fingerprints)
        arrays = self._read_cache(demo.name, key, len(segments))
        if arrays is None:
            self.stats["misses"] += 1
            arrays = [compute_arrays(demo, seg, self.model_provider, self.config) for seg in segments]
            self._write_cache(demo.name, key, arrays)
        else:
            self.stats["hits"] += 1
        skills = tuple(build_skill(demo, seg, a) for seg, a in zip(segments, arrays, strict=True))
        self.skills = [s for s in self.skills if s.demo != demo.name] + list(skills)
        self.demos[demo.name] = npz
        self.skipped.pop(demo.name, None)
        return skills

    def _fingerprint(self, category: str, needed_by: str) -> str:
        if category not in self._fingerprints:
            model = resolve_model(self.model_provider, category, f"demo {needed_by!r}")
            self._fingerprints[category] = model_fingerprint(model)
        return self._fingerprints[category]

    def _key(self, npz: Path, js: Path, fingerprints: dict[str, str]) -> str:
        h = hashlib.sha256()
        h.update(f"v{CACHE_VERSION}".encode())
        h.update(npz.read_bytes())
        h.update(js.read_bytes())
        h.update(json.dumps(self.config.to_dict(), sort_keys=True).encode())
        h.update(json.dumps(fingerprints, sort_keys=True).encode())
        return h.hexdigest()[:24]

    # ------------------------------------------------------------------------------------------- cache

    def _cache_path(self, demo_name: str, key: str) -> Path | None:
        return None if self.cache_dir is None else self.cache_dir / f"{demo_name}.{key}.npz"

    def _read_cache(self, demo_name: str, key: str, n_segments: int) -> list[dict[str, np.ndarray]] | None:
        p = self._cache_path(demo_name, key)
        if p is None or not p.exists():
            return None
        try:
            with np.load(p) as z:
                if int(z["n_segments"]) != n_segments:
                    return None
                out: list[dict[str, np.ndarray]] = [{} for _ in range(n_segments)]
                for k in z.files:
                    if k == "n_segments":
                        continue
                    i, name = k.split("/", 1)
                    out[int(i)][name] = z[k]
        except (OSError, ValueError, KeyError) as e:  # a damaged entry is recomputed
            log.warning("ignoring unreadable skill cache %s: %s", p, e)
            return None
        return out

    def _write_cache(self, demo_name: str, key: str, arrays: list[dict[str, np.ndarray]]) -> None:
        p = self._cache_path(demo_name, key)
        if p is None:
            return
        p.parent.mkdir(parents=True, exist_ok=True)
        ignore = p.parent / ".gitignore"
        if not ignore.exists():
            ignore.write_text("# generated skill feature cache\n*\n")
        for old in p.parent.glob(f"{demo_name}.*.npz"):
            if old != p and old.name.count(".") == 2:
                old.unlink(missing_ok=True)
        flat = {f"{i}/{k}": np.asarray(v) for i, a in enumerate(arrays) for k, v in a.items()}
        # A name of this process's own: trial workers build the same library at once, and a shared
        # temporary name let one worker move another's file away before its own os.replace.
        tmp = p.with_name(f"{p.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp.npz")
        np.savez(tmp, n_segments=np.array(len(arrays)), **flat)
        os.replace(tmp, p)

    # ------------------------------------------------------------------------------------------- queries

    def skills_by_name(self) -> dict[str, tuple[Skill, ...]]:
        """Skill type -> its skills (in demo order), e.g. ``{"pick": (...), "insert": (...)}``."""
        out: dict[str, list[Skill]] = {}
        for s in self.skills:
            out.setdefault(s.name, []).append(s)
        return {k: tuple(v) for k, v in out.items()}

    def skill(self, label: str) -> Skill:
        """The skill with demo-specific label ``label`` (e.g. ``mug_handle_pick``)."""
        for s in self.skills:
            if s.label == label:
                return s
        raise UnknownNameError("skill", label, [s.label for s in self.skills])

    def segments(self) -> tuple[Segment, ...]:
        return tuple(s.segment for s in self.skills)

    def picks(self) -> tuple[Skill, ...]:
        return tuple(s for s in self.skills if s.mode == HAND_OBJECT)

    def __iter__(self) -> Iterator[Skill]:
        return iter(self.skills)

    def __len__(self) -> int:
        return len(self.skills)

    def __repr__(self) -> str:
        return f"SkillLibrary({len(self.skills)} skills: {[s.label for s in self.skills]})"
