"""Blender as a client of the tests: a Python with ``bpy`` run in a subprocess.

``bpy`` (Blender as a Python module) is not a project dependency: it is large and pins its own
Python (bpy 5.0.1 needs 3.11). The tests look for an interpreter that imports it:
``$WARPSKIN_BPY_PYTHON`` first, else the one running the tests, and skip when neither does.
Scripts live in ``tests/blender/`` and print their result as one line ``JSON{...}``.
"""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).parent / "blender"
#: Seconds a Blender script may run (an import and a few evaluated frames).
TIMEOUT = 600


@functools.cache
def bpy_python() -> str | None:
    """An interpreter that imports ``bpy`` (``$WARPSKIN_BPY_PYTHON``, else this one), or None."""
    for candidate in (os.environ.get("WARPSKIN_BPY_PYTHON"), sys.executable):
        if candidate and subprocess.run([candidate, "-c", "import bpy"], capture_output=True,
                                        timeout=TIMEOUT, check=False).returncode == 0:
            return candidate
    return None


def bpy_python_or_skip() -> str:
    python = bpy_python()
    if python is None:
        pytest.skip("no Python with bpy (set WARPSKIN_BPY_PYTHON to one)")
    return python


def run_blender_script(script: str, *args, cwd: Path | None = None) -> dict:
    """Run ``tests/blender/<script>`` with the bpy interpreter; its ``JSON`` line, decoded.

    Skips the test when no interpreter has ``bpy``; fails it (with Blender's stderr) when the
    script fails or prints no result.
    """
    python = bpy_python_or_skip()
    done = subprocess.run([python, str(SCRIPTS / script), *map(str, args)], capture_output=True,
                          text=True, timeout=TIMEOUT, cwd=cwd, check=False)
    line = next((x for x in done.stdout.splitlines() if x.startswith("JSON")), None)
    assert done.returncode == 0 and line is not None, done.stderr[-4000:]
    return json.loads(line[4:])
