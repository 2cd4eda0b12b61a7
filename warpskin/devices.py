"""Warp devices: the one name → device lookup, and Warp's start without its no-driver notice.

Used by the library, the command line and the batch workers alike.
"""

from __future__ import annotations

import os
import sys

import warp as wp

from .errors import DeviceError

__all__ = ["get_device", "init_warp_quietly"]

#: What Warp's native code prints on every start on a machine without an NVIDIA driver.
_NO_DRIVER_NOTICE = "Could not find or load the NVIDIA CUDA driver"


def get_device(device: wp.context.Device | str | None = None) -> wp.context.Device:
    """``wp.get_device(device)``, with an error naming the devices this machine has.

    Raises:
        DeviceError: For a device name Warp does not know here (``"cuda:7"``, ``"gpu"``).
    """
    try:
        return wp.get_device(device)
    except (ValueError, RuntimeError, TypeError):
        available = ", ".join(str(d) for d in wp.get_devices())
        raise DeviceError(
            f"no Warp device {device!r} on this machine; available: {available}"
        ) from None


def init_warp_quietly() -> None:
    """Initialize Warp, dropping only its no-CUDA-driver notice from stderr.

    Warp's native code writes that line straight to file descriptor 2 on every start of a
    CPU-only machine; warpskin works on the CPU there, so the line is noise. Everything else
    Warp writes during initialization is passed on unchanged.
    """
    import tempfile

    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        captured.seek(0)
        text = captured.read().decode(errors="replace")
    for line in text.splitlines(keepends=True):
        if _NO_DRIVER_NOTICE not in line:
            sys.stderr.write(line)
