"""Input checks shared by the shape families: (N, 3) point arrays and positive parameters."""

from __future__ import annotations

import numpy as np

from nodtamp.errors import InvalidInputError


def validate_points(points: object, name: str = "points") -> np.ndarray:
    """Return ``points`` as a float64 (N, 3) array; raise InvalidInputError if it is not (N, 3) finite."""
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(
            name, type(points).__name__, "an (N, 3) array of finite floats (metres)"
        ) from exc
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InvalidInputError(
            name, f"array of shape {arr.shape}", "an (N, 3) array of finite floats (metres)"
        )
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        raise InvalidInputError(
            name,
            f"{int(bad.sum())} rows with NaN/inf (first at row {int(np.argmax(bad))})",
            "finite coordinates",
        )
    return arr


def check_positive(instance: object, *field_names: str) -> None:
    """Raise InvalidInputError unless every named attribute of ``instance`` is a finite number > 0."""
    for field_name in field_names:
        value = getattr(instance, field_name)
        if not (isinstance(value, (int, float, np.floating)) and np.isfinite(value) and value > 0):
            raise InvalidInputError(
                f"{type(instance).__name__}.{field_name}", value, "a finite number > 0 (metres)"
            )


def require(condition: bool, name: str, got: object, expected: str) -> None:
    """Raise InvalidInputError(name, got, expected) unless ``condition`` holds."""
    if not condition:
        raise InvalidInputError(name, got, expected)
