"""Trials as Ray tasks on a cluster (``nodtamp eval --ray auto|HOST:PORT``; extra ``nodtamp[ray]``).

:func:`ray_results` runs ``nodtamp.evaluate``'s trial function once per argument tuple, one CPU each, and
yields the trial lines as they finish; an interrupted driver cancels the trials still running.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from nodtamp.errors import InvalidInputError

__all__ = ["check_reachable", "ray_results"]


def check_reachable(address: str, timeout_s: float = 3.0) -> None:
    """A TCP connection to the head node's HOST:PORT opens, or a clear error."""
    import socket

    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise InvalidInputError("ray address", address, "'auto' (a running cluster) or HOST:PORT of a head node")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise InvalidInputError(
            "ray address", address, f"HOST:PORT of a running Ray head node (nothing answers there: {e})"
        ) from e


def ray_results(
    run: Callable[[tuple], dict[str, Any]], todo: list[tuple], address: str
) -> Iterable[dict[str, Any]]:
    """``run(args)`` for every ``args`` of ``todo`` as Ray tasks (one CPU each) on the cluster at
    ``address``, the results yielded as they finish."""
    try:
        import ray
    except ImportError as e:
        raise InvalidInputError("ray", address, "an installed Ray: pip install 'nodtamp[ray]'") from e
    if not ray.is_initialized():
        if address != "auto":
            check_reachable(address)  # Ray aborts the whole process when its GCS never answers
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        except (ConnectionError, ValueError, RuntimeError) as e:
            raise InvalidInputError(
                "ray address", address, f"'auto' (a running cluster) or HOST:PORT of a head node ({e})"
            ) from e
    task = ray.remote(num_cpus=1, max_retries=0)(run)
    pending = [task.remote(a) for a in todo]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:  # an interrupted driver leaves no trials running
            ray.cancel(ref, force=True)
