"""Error hierarchy: one root, every subclass names the bad input and the valid choices."""

from __future__ import annotations

from collections.abc import Iterable


class NodTampError(Exception):
    """Root of every error nodtamp raises on purpose."""


def _choices(valid: Iterable[object]) -> str:
    return ", ".join(sorted(repr(v) for v in valid))


class UnknownNameError(NodTampError, KeyError):
    """A name (category, task, method, object, ...) that is not one of the valid ones."""

    def __init__(self, kind: str, name: object, valid: Iterable[object]):
        self.kind, self.name, self.valid = kind, name, sorted(str(v) for v in valid)
        choices = _choices(self.valid) if self.valid else "(none available)"
        super().__init__(f"unknown {kind} {name!r}; valid choices: {choices}")

    def __str__(self) -> str:  # KeyError would otherwise quote the whole message
        return self.args[0]


class InvalidInputError(NodTampError, ValueError):
    """An argument with the wrong shape, type or value; says what was expected."""

    def __init__(self, name: str, got: object, expected: str):
        self.input_name, self.got, self.expected = name, got, expected
        super().__init__(f"invalid {name}: got {got}; expected {expected}")


class PDDLError(NodTampError, ValueError):
    """A PDDL file that does not parse or names unknown symbols (file, line, token)."""

    def __init__(self, path: str, line: int | None, token: str | None, message: str):
        self.path, self.line, self.token = path, line, token
        where = f"{path}:{line}" if line is not None else path
        tok = f" at {token!r}" if token else ""
        super().__init__(f"{where}: {message}{tok}")


class DemoFormatError(NodTampError, ValueError):
    """A demonstration file with missing fields, wrong shapes or no gripper switch."""

    def __init__(self, path: str, problem: str):
        self.path = path
        super().__init__(f"{path}: {problem}")


class LayoutError(NodTampError, RuntimeError):
    """No layout of a scene passed its checks within the tries: names the objects whose placement failed
    most often and the checks that rejected them (``objects``: ``(name, {check: rejections})``, most
    failures first; ``rejections``: check kind -> rejected layouts; ``tries``: layouts drawn)."""

    def __init__(
        self,
        scene: str,
        seed: int,
        tries: int,
        rejections: dict[str, int],
        objects: list[tuple[str, dict[str, int]]],
        hint: str,
    ):
        self.scene, self.seed, self.tries = scene, seed, tries
        self.rejections, self.objects = dict(rejections), list(objects)
        by_kind = ", ".join(f"{k} {n}" for k, n in self.rejections.items() if n) or "none"
        named = "; ".join(
            f"{name} ({', '.join(f'{check} {n}' for check, n in checks.items())})" for name, checks in self.objects
        )
        super().__init__(
            f"{scene}: no layout for seed {seed} in {tries} tries (rejected by {by_kind}); objects that could "
            f"not be placed, most failures first: {named or '(none recorded)'}; {hint}"
        )
