"""nodtamp: task and motion planning from a few demonstrations with neural object descriptors."""

from nodtamp.errors import NodTampError

__version__ = "0.1.0"

__all__ = ["NodTampError", "__version__"]
