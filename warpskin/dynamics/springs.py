"""Spring bone descriptions on the host: chains, colliders, collider groups (VRMC_springBone 1.0).

A :class:`SpringChain` names consecutive joints of a skeleton, parent → child. As in the VRM
1.0 extension, every joint but the last is simulated and the last one is the tail of the one
before it (it keeps its clip rotation); with ``tip`` the last joint is simulated too, its tail
at ``tip`` in its own frame. Settings are per simulated joint (a number applies to all).

Defaults are those of ``@pixiv/three-vrm-springbone`` (the reference implementation) when a
file leaves a value out; they equal the specification's except ``drag`` (the spec says 0.5,
the reference plays 0.4).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import WarpskinError

__all__ = ["Collider", "ColliderGroup", "SpringChain", "SpringError", "SpringSet"]

SHAPES = ("sphere", "capsule", "plane")


class SpringError(WarpskinError, ValueError):
    """A spring chain, collider or group that cannot be simulated."""


def _finite_vector(value: Any, what: str) -> np.ndarray:
    vector = np.asarray(value, dtype=np.float64)
    if vector.shape != (3,) or not np.isfinite(vector).all():
        raise SpringError(f"{what} must be 3 finite numbers, got {value!r}")
    return vector


@dataclass(eq=False)
class Collider:
    """A collision shape carried by a joint (VRMC_springBone ``colliders[]``).

    Attributes:
        joint: Joint name.
        shape: ``"sphere"``, ``"capsule"`` or ``"plane"`` (plane: the extended collider).
        offset: ``(3,)`` centre (sphere), head (capsule) or a point (plane) in the joint frame.
        radius: Radius (sphere, capsule), not scaled by the joint's world scale.
        tail: ``(3,)`` capsule tail in the joint frame.
        normal: ``(3,)`` plane normal in the joint frame (the tails stay on its side).
        inside: Extended collider: keep the tails inside the sphere / capsule.
    """

    joint: str
    shape: str = "sphere"
    offset: Any = (0.0, 0.0, 0.0)
    radius: float = 0.0
    tail: Any = (0.0, 0.0, 0.0)
    normal: Any = (0.0, 0.0, 1.0)
    inside: bool = False

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise SpringError(f"collider on {self.joint!r}: shape must be one of {SHAPES}, "
                              f"got {self.shape!r}")
        self.offset = _finite_vector(self.offset, f"collider on {self.joint!r}: offset")
        self.tail = _finite_vector(self.tail, f"collider on {self.joint!r}: tail")
        self.normal = _finite_vector(self.normal, f"collider on {self.joint!r}: normal")
        if self.shape == "plane" and np.linalg.norm(self.normal) < 1e-12:
            raise SpringError(f"collider on {self.joint!r}: plane normal is zero")
        radius = float(self.radius)
        if not (np.isfinite(radius) and radius >= 0):
            raise SpringError(f"collider on {self.joint!r}: radius must be >= 0, got {radius}")
        self.radius = radius
        if self.inside and self.shape == "plane":
            raise SpringError(f"collider on {self.joint!r}: a plane has no inside")
        self.inside = bool(self.inside)


@dataclass(eq=False)
class ColliderGroup:
    """Colliders that springs collide with together (``colliderGroups[]``).

    Attributes:
        colliders: Indices into :attr:`SpringSet.colliders`.
        name: Optional name.
    """

    colliders: Sequence[int]
    name: str = ""


def _per_joint(value: Any, count: int, what: str, *, low: float | None = 0.0,
               high: float | None = None) -> np.ndarray:
    values = np.broadcast_to(np.asarray(value, dtype=np.float64), (count,)).copy() \
        if np.ndim(value) == 0 else np.asarray(value, dtype=np.float64)
    if values.shape != (count,) or not np.isfinite(values).all():
        raise SpringError(f"{what}: expected a number or {count} finite numbers, got {value!r}")
    if low is not None and (values < low).any():
        raise SpringError(f"{what}: must be >= {low}, got {values.min():g}")
    if high is not None and (values > high).any():
        raise SpringError(f"{what}: must be <= {high}, got {values.max():g}")
    return values


@dataclass(eq=False)
class SpringChain:
    """Consecutive joints swinging as one spring (``springs[]`` of VRMC_springBone).

    Attributes:
        joints: Joint names, each the child of the one before.
        stiffness: Pull toward the rest direction (per simulated joint; 1/s, VRM units).
        drag: Velocity damping per step in ``[0, 1]`` (1 = no inertia).
        gravity_power: Gravity strength (per simulated joint).
        gravity_dir: ``(3,)`` or ``(n, 3)`` world gravity direction (not normalized, as in the
            reference).
        hit_radius: Radius of each tail sphere against colliders (not scaled).
        collider_groups: Indices into :attr:`SpringSet.groups`.
        center: Joint whose space the tails are kept in (the spring follows its motion
            without inertia), or None for world space.
        tip: ``(3,)`` tail of the last joint in its own frame: simulate it too (else the last
            joint is only the tail of the one before).
        name: Optional name.
    """

    joints: Sequence[str]
    stiffness: Any = 1.0
    drag: Any = 0.4
    gravity_power: Any = 0.0
    gravity_dir: Any = (0.0, -1.0, 0.0)
    hit_radius: Any = 0.0
    collider_groups: Sequence[int] = field(default_factory=tuple)
    center: str | None = None
    tip: Any = None
    name: str = ""

    def __post_init__(self) -> None:
        self.joints = [str(j) for j in self.joints]
        label = self.name or (self.joints[0] if self.joints else "?")
        minimum = 1 if self.tip is not None else 2
        if len(self.joints) < minimum:
            raise SpringError(f"spring {label!r}: needs at least {minimum} joints "
                              f"(got {len(self.joints)})")
        if len(set(self.joints)) != len(self.joints):
            raise SpringError(f"spring {label!r}: a joint is listed twice")
        n = self.link_count
        self.stiffness = _per_joint(self.stiffness, n, f"spring {label!r}: stiffness")
        self.drag = _per_joint(self.drag, n, f"spring {label!r}: drag", high=1.0)
        self.gravity_power = _per_joint(self.gravity_power, n,
                                        f"spring {label!r}: gravity_power")
        self.hit_radius = _per_joint(self.hit_radius, n, f"spring {label!r}: hit_radius")
        gravity = np.asarray(self.gravity_dir, dtype=np.float64)
        if gravity.shape == (3,):
            gravity = np.broadcast_to(gravity, (n, 3)).copy()
        if gravity.shape != (n, 3) or not np.isfinite(gravity).all():
            raise SpringError(f"spring {label!r}: gravity_dir must be (3,) or ({n}, 3) finite")
        self.gravity_dir = gravity
        self.collider_groups = [int(g) for g in self.collider_groups]
        if self.tip is not None:
            self.tip = _finite_vector(self.tip, f"spring {label!r}: tip")
            if np.linalg.norm(self.tip) < 1e-12:
                raise SpringError(f"spring {label!r}: tip is zero")

    @property
    def link_count(self) -> int:
        """Number of simulated joints."""
        return len(self.joints) - (0 if self.tip is not None else 1)


@dataclass(eq=False)
class SpringSet:
    """Every spring of a character, with the colliders and groups they refer to.

    Raises:
        SpringError: For a group naming a missing collider or a spring a missing group.
    """

    chains: list[SpringChain] = field(default_factory=list)
    colliders: list[Collider] = field(default_factory=list)
    groups: list[ColliderGroup] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.chains = list(self.chains)
        self.colliders = list(self.colliders)
        self.groups = list(self.groups)
        for g, group in enumerate(self.groups):
            for c in group.colliders:
                if not 0 <= int(c) < len(self.colliders):
                    raise SpringError(f"collider group {g}: collider {c} does not exist "
                                      f"({len(self.colliders)} colliders)")
        for s, chain in enumerate(self.chains):
            for g in chain.collider_groups:
                if not 0 <= g < len(self.groups):
                    raise SpringError(f"spring {s}: collider group {g} does not exist "
                                      f"({len(self.groups)} groups)")

    def __bool__(self) -> bool:
        return bool(self.chains)

    def chain_colliders(self, chain: SpringChain) -> list[int]:
        """The collider indices a chain tests, in group order (repeats kept, as the reference)."""
        return [int(c) for g in chain.collider_groups for c in self.groups[g].colliders]

    def summary(self) -> list[dict]:
        """``[{"joints": [...], "colliders": n}]``: each spring's joints and distinct colliders."""
        return [{"joints": list(chain.joints), "colliders": len(set(self.chain_colliders(chain)))}
                for chain in self.chains]
