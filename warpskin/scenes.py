"""Find and load scene files.

A scene file is a Python file defining ``build_scene(**options) -> Scene`` and starting with a
one-line module docstring (what ``warpskin scenes`` prints). A scene is named either by a path
to such a file or by the name of a bundled scene in the repository's ``scenes/`` folder
(``vertex_wave`` is ``scenes/vertex_wave.py``).

Bundled scenes read their meshes from the repository's ``data/`` folder with :func:`data_path`.
"""

from __future__ import annotations

import ast
import contextlib
import importlib.util
import inspect
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import SceneError, WarpskinError
from .scene import Scene

__all__ = [
    "DATA_DIR",
    "SCENES_DIR",
    "SceneInfo",
    "data_path",
    "find_scene",
    "list_scenes",
    "load_scene",
    "scene_error",
    "scene_errors",
    "scene_options",
]

_ROOT = Path(__file__).resolve().parents[1]
#: Folder of the bundled scenes (``<repository>/scenes``).
SCENES_DIR = Path(os.environ.get("WARPSKIN_SCENES", _ROOT / "scenes"))
#: Folder of the bundled meshes (``<repository>/data``).
DATA_DIR = Path(os.environ.get("WARPSKIN_DATA", _ROOT / "data"))


@dataclass(frozen=True)
class SceneInfo:
    """A scene file: its name, path and one-line summary."""

    name: str
    path: Path
    summary: str


def data_path(name: str) -> Path:
    """Path of a bundled mesh (``data/<name>``).

    Raises:
        SceneError: If the file does not exist.
    """
    path = DATA_DIR / name
    if not path.is_file():
        raise SceneError(f"bundled mesh {name!r} not found in {DATA_DIR}")
    return path


def _summary(path: Path) -> str:
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    except (OSError, SyntaxError, UnicodeDecodeError) as exc:
        return f"(cannot read: {exc.__class__.__name__})"
    doc = ast.get_docstring(tree) or ""
    return doc.strip().splitlines()[0] if doc.strip() else ""


def list_scenes(folder: str | os.PathLike | None = None) -> list[SceneInfo]:
    """The bundled scenes (every ``*.py`` of ``folder``, default :data:`SCENES_DIR`), by name."""
    folder = Path(folder) if folder is not None else SCENES_DIR
    if not folder.is_dir():
        return []
    return [
        SceneInfo(path.stem, path, _summary(path))
        for path in sorted(folder.glob("*.py"))
        if not path.name.startswith("_")
    ]


def find_scene(scene: str | os.PathLike) -> Path:
    """The file of ``scene``: a path to a ``.py`` file, or the name of a bundled scene.

    Raises:
        SceneError: If no such file or bundled scene exists.
    """
    text = str(scene)
    path = Path(text)
    if path.suffix == ".py" or os.sep in text or "/" in text:
        if not path.is_file():
            raise SceneError(f"scene file {text} does not exist")
        return path
    candidate = SCENES_DIR / f"{text}.py"
    if candidate.is_file():
        return candidate
    names = ", ".join(info.name for info in list_scenes()) or "none"
    raise SceneError(f"no scene named {text!r}; bundled scenes: {names}")


def _scene_line(path: Path, exc: BaseException) -> int | None:
    """Line of the innermost traceback frame of ``exc`` in the scene file ``path``, if any."""
    target = path.resolve()
    line = None
    if isinstance(exc, SyntaxError) and exc.filename and Path(exc.filename).resolve() == target:
        line = exc.lineno
    tb = exc.__traceback__
    while tb is not None:
        if Path(tb.tb_frame.f_code.co_filename).resolve() == target:
            line = tb.tb_lineno
        tb = tb.tb_next
    return line


def scene_error(path: str | os.PathLike, exc: BaseException, doing: str) -> SceneError:
    """A one-line :class:`SceneError` for ``exc`` raised by the scene file ``path``.

    The message is ``"<path>:<line>: <doing>: <Type>: <message>"``, the line being the scene
    file's innermost line in the traceback (omitted when the scene file is not in it); a
    ``sys.exit`` called by the scene is reported as such.
    """
    path = Path(path)
    line = _scene_line(path, exc)
    where = f"{path}:{line}" if line is not None else str(path)
    if isinstance(exc, SystemExit):
        return SceneError(f"{where}: {doing}: the scene called sys.exit({exc.code!r})")
    return SceneError(f"{where}: {doing}: {exc.__class__.__name__}: {exc}")


@contextlib.contextmanager
def scene_errors(scene: str | os.PathLike, doing: str = "error during the bake"):
    """Turn an exception raised by the code of scene file ``scene`` into a :class:`SceneError`.

    Wrap the evaluation of a loaded scene (a bake) in it: an exception whose traceback passes
    through the scene file (a deformer's callback, a parameter function) or a ``sys.exit``
    becomes one line naming the file and the line; other exceptions pass unchanged.
    """
    path = find_scene(scene)
    try:
        yield path
    except WarpskinError:
        raise
    except SystemExit as exc:
        raise scene_error(path, exc, doing) from None
    except Exception as exc:
        if _scene_line(path, exc) is None:
            raise
        raise scene_error(path, exc, doing) from None


_modules: dict[tuple[str, int], Any] = {}


def _load_module(path: Path) -> Any:
    """Import a scene file once per (path, modification time)."""
    key = (str(path.resolve()), path.stat().st_mtime_ns)
    if key in _modules:
        return _modules[key]
    module = _import_file(path)
    _modules[key] = module
    return module


def _import_file(path: Path) -> Any:
    module_name = f"warpskin_scene_{path.stem}_{abs(hash(str(path.resolve()))):x}"
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise SceneError(f"{path}: not a loadable Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    folder = str(path.resolve().parent)
    sys.path.insert(0, folder)  # scene files may import helper modules beside them (_lab.py)
    try:
        spec.loader.exec_module(module)
    except SceneError:
        raise
    except (Exception, SystemExit) as exc:
        sys.modules.pop(module_name, None)
        raise scene_error(path, exc, "error while loading") from None
    finally:
        sys.path.remove(folder)
    return module


def scene_options(scene: str | os.PathLike) -> dict[str, Any]:
    """Keyword options of a scene's ``build_scene`` with their defaults."""
    module = _load_module(find_scene(scene))
    build = getattr(module, "build_scene", None)
    if build is None:
        return {}
    return {
        name: (None if p.default is inspect.Parameter.empty else p.default)
        for name, p in inspect.signature(build).parameters.items()
        if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)
    }


def load_scene(scene: str | os.PathLike, **options: Any) -> Scene:
    """Build the scene named ``scene`` (path or bundled name) with ``build_scene(**options)``.

    Options the scene's ``build_scene`` does not accept raise an error naming them.

    Raises:
        SceneError: If the file is missing, fails to import, has no ``build_scene``, rejects
            an option, raises while building, or returns something other than a Scene.
    """
    path = find_scene(scene)
    module = _load_module(path)
    build = getattr(module, "build_scene", None)
    if not callable(build):
        raise SceneError(f"{path}: defines no build_scene(**options) function")
    signature = inspect.signature(build)
    accepts_any = any(p.kind is p.VAR_KEYWORD for p in signature.parameters.values())
    if not accepts_any:
        unknown = sorted(set(options) - set(signature.parameters))
        if unknown:
            known = ", ".join(signature.parameters) or "none"
            raise SceneError(
                f"{path.stem}: unknown option(s) {', '.join(unknown)}; this scene accepts: {known}"
            )
    try:
        result = build(**options)
    except SceneError:
        raise
    except (Exception, SystemExit) as exc:
        raise scene_error(path, exc, "build_scene failed") from None
    if not isinstance(result, Scene):
        raise SceneError(f"{path}: build_scene returned {type(result).__name__}, not a Scene")
    return result
