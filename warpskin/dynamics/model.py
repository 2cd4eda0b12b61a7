"""Spring bones on a Warp device, split like a simulator: a static model, states, a step.

:class:`SpringModel` is built once from a skeleton and a :class:`~.springs.SpringSet`: every
chain's links (simulated joints) in CSR order, their rest transforms and settings, the
colliders each link tests. :meth:`SpringModel.state` allocates a :class:`SpringState` (tails,
previous tails, the children's world positions as of the last update, the links' local
rotations). :meth:`SpringModel.step` advances ``state_in`` to ``state_out`` by ``dt`` on a
:class:`~warpskin.skeleton.DeviceSkeleton` whose ``local`` holds the clip's pose:

1. the links' joints get their simulated rotations (one launch over every link), FK;
2. colliders are placed (one launch over every collider);
3. per dependency stage (a chain hanging below another chain's joint is one stage later):
   one launch over the stage's chains, then FK.

Nothing is allocated and no value goes back to the host, so a step can be recorded in a CUDA
graph; each chain runs on one thread without atomics, so a step gives the same bits every run.
Semantics: :mod:`warpskin.kernels.springbone` (three-vrm's, where it departs from the spec).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import warp as wp

from .. import transforms
from ..errors import SkeletonError
from ..kernels import springbone as kernels
from ..launch import launch_elements
from ..mesh import get_device
from ..skeleton import DeviceSkeleton, Skeleton
from .springs import SHAPES, SpringError, SpringSet

__all__ = ["SpringModel", "SpringState"]


@dataclass(eq=False)
class SpringState:
    """Per-link dynamic state (``(L,)`` device arrays).

    Attributes:
        tail: Tail positions in the chain's center space.
        prev_tail: Tails of the step before.
        child_world: World position of each link's child as of the last update (its bone
            length is measured against it).
        rotation: The link joint's simulated local rotation ``(x, y, z, w)``.
    """

    tail: wp.array
    prev_tail: wp.array
    child_world: wp.array
    rotation: wp.array

    def assign(self, other: SpringState) -> None:
        """Copy ``other`` into this state (device copies, no allocation)."""
        for name in ("tail", "prev_tail", "child_world", "rotation"):
            wp.copy(getattr(self, name), getattr(other, name))


class SpringModel:
    """The static spring data of one skeleton on one device.

    Args:
        skeleton: The skeleton whose joints the springs name.
        springs: Chains, colliders and groups.
        device: Warp device.

    Attributes:
        link_joints: ``(L,)`` stored joint index of every simulated joint, chain by chain.
        stages: ``[(first chain, chain count)]`` per dependency stage.

    Raises:
        SpringError: For an unknown joint, joints that are not parent → child, a joint in two
            springs, or a zero-length bone.
    """

    def __init__(self, skeleton: Skeleton, springs: SpringSet, device=None):
        self.skeleton = skeleton
        self.springs = springs
        self.device = get_device(device)
        self._build_host()
        self._upload()

    # -- host tables -------------------------------------------------------------------------
    def _joint(self, name: str, what: str) -> int:
        try:
            return self.skeleton.index(name)
        except (SkeletonError, KeyError):
            raise SpringError(f"{what}: no joint named {name!r} in the skeleton") from None

    def _build_host(self) -> None:
        skeleton = self.skeleton
        parents = skeleton.parents
        rest = skeleton.rest_local
        chains = []
        owner: dict[int, int] = {}
        for c, chain in enumerate(self.springs.chains):
            what = f"spring {c} ({chain.name or chain.joints[0]})"
            joints = [self._joint(n, what) for n in chain.joints]
            for a, b in zip(joints, joints[1:], strict=False):
                if parents[b] != a:
                    raise SpringError(f"{what}: joint {skeleton.names[b]!r} is not a child of "
                                      f"{skeleton.names[a]!r}")
            links = joints[: chain.link_count]
            for j in links:
                if j in owner:
                    raise SpringError(f"{what}: joint {skeleton.names[j]!r} is already "
                                      f"simulated by spring {owner[j]}")
                owner[j] = c
            children = [rest[joints[k + 1]][:3, 3] if k + 1 < len(joints) else chain.tip
                        for k in range(len(links))]
            for j, child in zip(links, children, strict=True):
                if np.linalg.norm(child) < 1e-9:
                    raise SpringError(f"{what}: joint {skeleton.names[j]!r} has a zero-length "
                                      "bone (its child sits on it)")
            center = -1 if chain.center is None else self._joint(chain.center, f"{what} center")
            chains.append((c, chain, links, children, center))
        # dependency stages: a chain below another chain's simulated joint comes after it
        stage_of: dict[int, int] = {}

        def stage(c: int) -> int:
            if c not in stage_of:
                _, _, links, _, _ = chains[c]
                level = 0
                p = int(parents[links[0]])
                while p >= 0:
                    if p in owner:
                        level = max(level, stage(owner[p]) + 1)
                    p = int(parents[p])
                stage_of[c] = level
            return stage_of[c]

        order = sorted(range(len(chains)), key=lambda c: (stage(c), c))
        self.chain_order = order
        levels = [stage(c) for c in order]
        self.stages = []
        for level in sorted(set(levels)):
            first = levels.index(level)
            self.stages.append((first, levels.count(level)))
        used = sorted({i for chain in self.springs.chains
                       for i in self.springs.chain_colliders(chain)})
        self.collider_slot = {i: k for k, i in enumerate(used)}
        link_joint, rest_local, rest_rot, rest_t, rest_s, axis, child_t = [], [], [], [], [], [], []
        params, gravity, collider_start, collider_list = [], [], [0], []
        chain_start, chain_parent, chain_center = [0], [], []
        for c in order:
            _, chain, links, children, center = chains[c]
            colliders = [self.collider_slot[i] for i in self.springs.chain_colliders(chain)]
            for k, (j, child) in enumerate(zip(links, children, strict=True)):
                t, r, s = transforms.decompose_trs(rest[j])
                link_joint.append(j)
                rest_local.append(rest[j])
                rest_rot.append(r)
                rest_t.append(t)
                rest_s.append(s)
                axis.append(child / np.linalg.norm(child))
                child_t.append(child)
                params.append((chain.stiffness[k], chain.drag[k], chain.gravity_power[k],
                               chain.hit_radius[k]))
                gravity.append(chain.gravity_dir[k])
                collider_list.extend(colliders)
                collider_start.append(len(collider_list))
            chain_start.append(len(link_joint))
            chain_parent.append(int(parents[links[0]]))
            chain_center.append(center)
        self.link_joints = np.asarray(link_joint, dtype=np.int32)
        self.host = {
            "chain_start": np.asarray(chain_start, np.int32),
            "chain_parent": np.asarray(chain_parent, np.int32),
            "chain_center": np.asarray(chain_center, np.int32),
            "link_joint": self.link_joints,
            "link_rest_local": np.asarray(rest_local, np.float64).reshape(-1, 4, 4),
            "link_rest_rotation": np.asarray(rest_rot, np.float64).reshape(-1, 4),
            "link_rest_translation": np.asarray(rest_t, np.float64).reshape(-1, 3),
            "link_rest_scale": np.asarray(rest_s, np.float64).reshape(-1, 3),
            "link_axis": np.asarray(axis, np.float64).reshape(-1, 3),
            "link_child_translation": np.asarray(child_t, np.float64).reshape(-1, 3),
            "link_params": np.asarray(params, np.float64).reshape(-1, 4),
            "link_gravity": np.asarray(gravity, np.float64).reshape(-1, 3),
            "link_collider_start": np.asarray(collider_start, np.int32),
            "link_colliders": np.asarray(collider_list, np.int32),
        }
        kinds, inside, radius, offset, tail, joint = [], [], [], [], [], []
        for i in used:
            collider = self.springs.colliders[i]
            joint.append(self._joint(collider.joint, f"collider {i}"))
            kinds.append(SHAPES.index(collider.shape))
            inside.append(int(collider.inside))
            radius.append(collider.radius)
            offset.append(collider.offset)
            tail.append(collider.normal if collider.shape == "plane" else collider.tail)
        self.host.update({
            "collider_joint": np.asarray(joint, np.int32),
            "collider_kind": np.asarray(kinds, np.int32),
            "collider_inside": np.asarray(inside, np.int32),
            "collider_radius": np.asarray(radius, np.float64),
            "collider_offset": np.asarray(offset, np.float64).reshape(-1, 3),
            "collider_tail": np.asarray(tail, np.float64).reshape(-1, 3),
        })

    def _upload(self) -> None:
        dtypes = {"link_rest_local": wp.mat44, "link_rest_rotation": wp.quat,
                  "link_params": wp.vec4, "collider_radius": wp.float32}
        self.arrays = {}
        for name, values in self.host.items():
            if values.dtype == np.int32:
                dtype = wp.int32
            else:
                dtype = dtypes.get(name, wp.vec3)
                values = values.astype(np.float32)
            self.arrays[name] = wp.array(values, dtype=dtype, device=self.device)
        n = self.collider_count
        self.collider_head = wp.zeros(n, dtype=wp.vec3, device=self.device)
        self.collider_axis = wp.zeros(n, dtype=wp.vec3, device=self.device)

    # -- sizes ---------------------------------------------------------------------------------
    @property
    def chain_count(self) -> int:
        return len(self.host["chain_parent"])

    @property
    def link_count(self) -> int:
        return len(self.link_joints)

    @property
    def collider_count(self) -> int:
        return len(self.host["collider_joint"])

    # -- states ---------------------------------------------------------------------------------
    def state(self) -> SpringState:
        """Allocate a state (zeros: call :meth:`init` before stepping)."""
        n = self.link_count
        return SpringState(
            tail=wp.zeros(n, dtype=wp.vec3, device=self.device),
            prev_tail=wp.zeros(n, dtype=wp.vec3, device=self.device),
            child_world=wp.zeros(n, dtype=wp.vec3, device=self.device),
            rotation=wp.zeros(n, dtype=wp.quat, device=self.device),
        )

    def _check(self, skeleton: DeviceSkeleton) -> None:
        if skeleton.joint_count != self.skeleton.joint_count or skeleton.device != self.device:
            raise SpringError(f"the device skeleton has {skeleton.joint_count} joints on "
                              f"{skeleton.device}; the springs need {self.skeleton.joint_count} "
                              f"on {self.device}")

    def init(self, state: SpringState, skeleton: DeviceSkeleton) -> None:
        """Rest state under the pose in ``skeleton.local`` (three-vrm's ``setInitState``).

        The links' joints are set to their rest transforms; ``skeleton.world``/``skin`` end
        up as the FK of that pose.
        """
        self._check(skeleton)
        a = self.arrays
        skeleton.update()
        for first, count in self.stages:
            launch_elements(
                kernels.init_spring_chains_kernel, count,
                inputs=[first, a["chain_start"], a["chain_parent"], a["chain_center"],
                        a["link_joint"], a["link_rest_local"], a["link_rest_rotation"],
                        a["link_child_translation"], skeleton.world],
                outputs=[skeleton.local, state.tail, state.prev_tail, state.child_world,
                         state.rotation],
                device=self.device,
            )
            skeleton.update()

    def pose_links(self, state: SpringState, skeleton: DeviceSkeleton) -> None:
        """Write the links' simulated local transforms of ``state`` into ``skeleton.local``."""
        a = self.arrays
        launch_elements(
            kernels.pose_spring_links_kernel, self.link_count,
            inputs=[a["link_joint"], a["link_rest_translation"], a["link_rest_scale"],
                    state.rotation],
            outputs=[skeleton.local],
            device=self.device,
        )

    def step(self, state_in: SpringState, state_out: SpringState, dt: float,
             skeleton: DeviceSkeleton) -> None:
        """Advance ``state_in`` by ``dt`` seconds into ``state_out`` (see the module docstring).

        Args:
            state_in: The state before the step (read only).
            state_out: The state after the step (another state: the steps ping-pong).
            dt: Seconds (> 0).
            skeleton: ``local`` holds the clip's pose at the end of the step; on return
                ``local`` has the simulated rotations and ``world``/``skin`` are their FK.
        """
        if not dt > 0:
            raise SpringError(f"spring step: dt must be > 0, got {dt}")
        if state_in is state_out:
            raise SpringError("spring step: state_in and state_out must be different states")
        self._check(skeleton)
        a = self.arrays
        self.pose_links(state_in, skeleton)
        skeleton.update()
        launch_elements(
            kernels.place_colliders_kernel, self.collider_count,
            inputs=[a["collider_joint"], a["collider_offset"], a["collider_tail"],
                    a["collider_kind"], skeleton.world],
            outputs=[self.collider_head, self.collider_axis],
            device=self.device,
        )
        for first, count in self.stages:
            launch_elements(
                kernels.step_spring_chains_kernel, count,
                inputs=[first, float(dt), a["chain_start"], a["chain_parent"],
                        a["chain_center"], a["link_joint"], a["link_rest_local"],
                        a["link_rest_rotation"], a["link_rest_translation"],
                        a["link_rest_scale"], a["link_axis"], a["link_child_translation"],
                        a["link_params"], a["link_gravity"], a["link_collider_start"],
                        a["link_colliders"], a["collider_kind"], a["collider_inside"],
                        a["collider_radius"], self.collider_head, self.collider_axis,
                        state_in.tail, state_in.prev_tail, state_in.child_world,
                        skeleton.world],
                outputs=[skeleton.local, state_out.tail, state_out.prev_tail,
                         state_out.child_world, state_out.rotation],
                device=self.device,
            )
            skeleton.update()
