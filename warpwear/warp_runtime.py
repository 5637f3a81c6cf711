"""One place that initialises Warp for warpwear (quiet start-up, device names)."""

from __future__ import annotations

import functools

__all__ = ["init_warp", "resolve_device"]


@functools.cache
def init_warp() -> None:
    """Import and initialise Warp once, without the banner."""
    import warp as wp

    wp.config.quiet = True
    wp.init()


def resolve_device(device: str | None) -> str:
    """Normalise a device name (``cpu``, ``cuda``, ``cuda:0``); ``None`` means ``cpu``.

    Raises a :class:`~warpwear.errors.ConfigError` that lists the available devices when the requested
    one does not exist (for example ``cuda:0`` on a machine without a GPU).
    """
    import warp as wp

    from .errors import ConfigError

    init_warp()
    name = "cpu" if device in (None, "") else str(device)
    try:
        return str(wp.get_device(name))
    except Exception as exc:  # warp raises a plain RuntimeError for unknown devices
        available = ", ".join(str(d) for d in wp.get_devices())
        raise ConfigError(
            f"device {name!r} is not available here (available: {available}); use --device cpu"
        ) from exc
