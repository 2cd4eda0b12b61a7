"""Helpers shared by several subcommands (not a subcommand itself: the name starts with ``_``)."""

from __future__ import annotations

__all__ = ["add_outside_uris_option", "add_weld_option", "read_mesh"]


def add_weld_option(parser) -> None:
    """The ``--weld`` flag of the subcommands that read a mesh file."""
    parser.add_argument("--weld", action="store_true",
                        help="merge coincident vertices after loading (an unwelded mesh, each "
                        "face with its own corners, has no neighbours across faces); the "
                        "output then has fewer vertices")


def add_outside_uris_option(parser) -> None:
    """The ``--allow-outside-uris`` flag of the subcommands that read rig files."""
    parser.add_argument("--allow-outside-uris", action="store_true",
                        help="rigs: read glTF buffers and USD layers outside the file's "
                        "folder (absolute paths, ..); refused by default (docs/IMPORT.md)")


def read_mesh(path: str, *, weld: bool = False):
    """``(mesh, merged)``: the mesh file at ``path``, welded when ``weld`` (with the count)."""
    from ..mesh import load_mesh

    mesh = load_mesh(path, check=not weld)
    if not weld:
        return mesh, 0
    welded = mesh.weld()
    welded.check()
    return welded, mesh.vertex_count - welded.vertex_count
