"""Helpers shared by several subcommands (not a subcommand itself: the name starts with ``_``)."""

from __future__ import annotations

from ..errors import WarpskinError


class DeviceError(WarpskinError, ValueError):
    """The requested Warp device does not exist on this machine."""


def resolve_device(name: str):
    """The Warp device called ``name`` (``cpu``, ``cuda:0`` ...).

    Raises:
        DeviceError: If there is no such device here; the message lists the available ones.
    """
    import warp as wp

    try:
        return wp.get_device(name)
    except (ValueError, RuntimeError):
        available = ", ".join(str(d) for d in wp.get_devices())
        raise DeviceError(
            f"no Warp device {name!r} on this machine; available: {available}"
        ) from None
