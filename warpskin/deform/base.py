"""The deformer interface shared by surface, rigid, local and skeletal deformers.

Life cycle: ``bind(mesh, device)`` once (upload static data, allocate every buffer the deformer
needs), then ``apply(points_in, points_out, time)`` once per frame, which launches kernels and
allocates nothing. ``points_in`` and ``points_out`` are distinct ``wp.array(dtype=wp.vec3)`` of
``V`` points on the bound device. Time-varying parameters are evaluated on the host in
``apply`` from ``time.t`` (normalized) or ``time.seconds``.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import warp as wp

from ..mesh import DeviceMesh, Mesh, get_device
from ..timeline import FrameTime, Timeline

__all__ = ["Deformer", "DeformerStack", "SphereHelper"]


@dataclass(frozen=True)
class SphereHelper:
    """An influence sphere to draw (the lab's ``draw_sphere``), in mesh coordinates.

    Attributes:
        name: Prim-name friendly label.
        center: ``(3,)`` centre in metres, at the frame it was asked for.
        radius: Radius in metres.
    """

    name: str
    center: np.ndarray
    radius: float


class Deformer(abc.ABC):
    """Base class of every deformer.

    Subclasses implement :meth:`apply`; they may extend :meth:`bind` to allocate buffers (call
    ``super().bind``) and :meth:`helpers` to expose display geometry.
    """

    #: Short name used in prim names and messages.
    name: str = "deformer"

    mesh: Mesh | None = None
    device: wp.context.Device | None = None
    device_mesh: DeviceMesh | None = None

    def bind(self, mesh: Mesh, device: wp.context.Device | str | None = None) -> None:
        """Attach to ``mesh`` on ``device``: upload static data, allocate per-frame buffers."""
        self.mesh = mesh
        self.device = get_device(device)
        self.device_mesh = mesh.to_device(self.device)

    @abc.abstractmethod
    def apply(self, points_in: wp.array, points_out: wp.array, time: FrameTime) -> None:
        """Write the deformed ``points_in`` to ``points_out`` at ``time``; allocates nothing."""

    def helpers(self, time: FrameTime) -> list[SphereHelper]:
        """Display geometry (influence spheres) at ``time``; none by default."""
        return []

    def deform(
        self,
        mesh: Mesh,
        t: float = 0.0,
        *,
        device: wp.context.Device | str | None = None,
        points: np.ndarray | None = None,
    ) -> np.ndarray:
        """One-shot convenience: bind, deform at normalized time ``t``, return host points.

        Args:
            mesh: The mesh to deform.
            t: Normalized time in ``[0, 1]``.
            device: Warp device.
            points: ``(V, 3)`` input positions; the mesh's own points by default.

        Returns:
            ``(V, 3)`` float32 deformed positions.
        """
        self.bind(mesh, device)
        source = mesh.points if points is None else points
        points_in = wp.array(np.asarray(source, np.float32), dtype=wp.vec3, device=self.device)
        points_out = wp.empty_like(points_in)
        self.apply(points_in, points_out, Timeline(2).at_t(t))
        return points_out.numpy()


class DeformerStack(Deformer):
    """Deformers applied in order, each reading the previous one's output.

    Two ping-pong buffers are allocated in :meth:`bind`; :meth:`apply` allocates nothing.
    """

    name = "stack"

    def __init__(self, deformers: Sequence[Deformer]):
        self.deformers = list(deformers)

    def bind(self, mesh: Mesh, device: wp.context.Device | str | None = None) -> None:
        super().bind(mesh, device)
        for deformer in self.deformers:
            deformer.bind(mesh, self.device)
        v = mesh.vertex_count
        self._buffers = [wp.empty(v, dtype=wp.vec3, device=self.device) for _ in range(2)]

    def apply(self, points_in: wp.array, points_out: wp.array, time: FrameTime) -> None:
        if not self.deformers:
            wp.copy(points_out, points_in)
            return
        source = points_in
        for k, deformer in enumerate(self.deformers):
            last = k == len(self.deformers) - 1
            target = points_out if last else self._buffers[k % 2]
            deformer.apply(source, target, time)
            source = target

    def helpers(self, time: FrameTime) -> list[SphereHelper]:
        return [helper for deformer in self.deformers for helper in deformer.helpers(time)]
