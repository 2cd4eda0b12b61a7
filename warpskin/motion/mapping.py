"""Which joint of one skeleton plays which joint of another: automatic, from names.

:func:`auto_map` reads each joint name as words (``LeftUpLeg`` → left, up, leg; ``B_Hip_Left``
→ b, hip, left; ``thigh.L`` → thigh, l), finds its side and its role, then pairs joints of the
same role and side:

* Side: ``Left`` / ``Right`` anywhere in the name, or a lone ``L`` / ``R`` word (``_l``,
  ``.L``, ``LHipJoint``) when the skeleton also has the mirrored name (``B_Root_Pelvis_L``
  has no ``_R`` twin, so its ``L`` is not a side).
* Roles (the first rule that fits; "sided" roles need a side, the others must have none):
  toe (toe, toes, toebase, ball), foot (foot, ankle), leg (leg, knee, shin, calf, lower leg;
  after "upleg"), upleg (upleg, up leg, upper leg, thigh; a sided ``hip``), hand (hand,
  wrist), forearm (forearm, fore arm, lower arm, elbow), arm (arm, upperarm, upper arm),
  shoulder (shoulder, clavicle, collar), head, neck, spine (spine, back, chest, torso,
  abdomen), hips (hips, hip, pelvis).
* Chains: the central roles hips, spine, neck are chains. Hips takes the candidate nearest
  the root; a spine or neck chain is its candidates ordered root to tip along one path,
  and two chains of other lengths are paired end to end (first with first, last with last,
  the middle evenly); the joints of the longer chain left out are unmapped intermediates.
  A skeleton without a ``head`` joint whose neck chain has several joints uses the chain's
  last joint as its head (the shared human's ``B_Neck`` carries the face).
* Ties in a sided role (``LHipJoint`` and ``LeftUpLeg`` are both thighs by name): a strong
  word (``upleg``, ``thigh``) beats a weak one (``hip``), then the deeper joint of one path
  wins; each role of each side takes one joint.
* Same names: a joint no role pairs (fingers, props, every joint of a skeleton retargeted onto
  a copy of itself) maps to the source joint of exactly its name, when that one is free.

A TOML file overrides it (:func:`load_joint_map`)::

    [joints]                # target joint = "source joint"; "" leaves a target joint unmapped
    B_Neck = "Head"
    B_Spine2 = "Spine"

:func:`map_joints` returns a :class:`JointMapping`: what mapped, and for every joint left out
why.
"""

from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..skeleton import Skeleton
from .errors import MotionError
from .joints import is_ancestor

__all__ = ["JointMapping", "auto_map", "joint_roles", "load_joint_map", "map_joints"]

_WORDS = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")
_SIDE_WORDS = {"left": "L", "right": "R", "lft": "L", "rgt": "R"}
_SIDE_LETTERS = {"l": "L", "r": "R"}
_MIRROR = {"L": "R", "R": "L", "l": "r", "r": "l", "Left": "Right", "Right": "Left",
           "left": "right", "right": "left", "LEFT": "RIGHT", "RIGHT": "LEFT"}

#: Sided roles: (role, strong phrases, weak phrases), tried in this order; a phrase is a
#: tuple of consecutive words (one word, or two that must follow each other).
_SIDED = (
    ("toe", [("toe",), ("toes",), ("toebase",), ("toe", "base"), ("ball",)], []),
    ("foot", [("foot",), ("ankle",)], []),
    ("upleg", [("upleg",), ("up", "leg"), ("upper", "leg"), ("upperleg",), ("thigh",)],
     [("hip",)]),
    ("leg", [("leg",), ("knee",), ("shin",), ("calf",), ("lowerleg",), ("lower", "leg")], []),
    ("hand", [("hand",), ("wrist",)], []),
    ("forearm", [("forearm",), ("fore", "arm"), ("lowerarm",), ("lower", "arm"), ("elbow",)],
     []),
    ("arm", [("upperarm",), ("upper", "arm"), ("arm",)], []),
    ("shoulder", [("shoulder",), ("clavicle",), ("collar",)], []),
)
_CENTRAL = (
    ("head", [("head",)]),
    ("neck", [("neck",)]),
    ("spine", [("spine",), ("back",), ("chest",), ("torso",), ("abdomen",)]),
    ("hips", [("hips",), ("hip",), ("pelvis",)]),
)
#: Words a joint name may carry that say nothing of its role (fingers make a hand joint's
#: children unmatched: they name no role).
_BLOCKERS = {"finger", "fingers", "thumb", "index", "middle", "ring", "pinky", "eye", "jaw",
             "lip", "brow", "cheek", "tail", "ear", "twist", "roll", "end", "tip", "nub",
             "ik", "pole", "target", "lid", "mouth"}


def words(name: str) -> list[str]:
    """Lower-case words of a joint name (camel case, ``_``, ``.``, digits split)."""
    return [w.lower() for w in _WORDS.findall(name)]


def _has(ws: list[str], phrase: tuple[str, ...]) -> bool:
    n = len(phrase)
    return any(tuple(ws[k:k + n]) == phrase for k in range(len(ws) - n + 1))


def _side(name: str, names: set[str]) -> tuple[str | None, list[str]]:
    """``("L" | "R" | None, the name's words without the side word)``."""
    raw = _WORDS.findall(name)
    ws = [w.lower() for w in raw]
    for k, w in enumerate(ws):
        if w in _SIDE_WORDS:
            return _SIDE_WORDS[w], ws[:k] + ws[k + 1:]
    for k, w in enumerate(ws):
        if w in _SIDE_LETTERS:
            mirrored = _mirror_name(name, raw, k)
            if mirrored is not None and mirrored in names:
                return _SIDE_LETTERS[w], ws[:k] + ws[k + 1:]
    return None, ws


def _mirror_name(name: str, raw: list[str], k: int) -> str | None:
    """``name`` with its ``k``-th word (a side letter) swapped for the other side's."""
    spans = [m.span() for m in _WORDS.finditer(name)]
    a, b = spans[k]
    other = _MIRROR.get(raw[k])
    return None if other is None else name[:a] + other + name[b:]


@dataclass(frozen=True)
class _Role:
    role: str
    side: str | None
    strong: bool


def joint_roles(skeleton: Skeleton) -> dict[int, _Role]:
    """``{stored joint index: role}`` of the joints whose names match a rule."""
    names = set(skeleton.names)
    out: dict[int, _Role] = {}
    for j, name in enumerate(skeleton.names):
        side, ws = _side(name, names)
        if any(w in _BLOCKERS for w in ws):
            continue
        if side is not None:
            for role, strong, weak in _SIDED:
                if any(_has(ws, p) for p in strong):
                    out[j] = _Role(role, side, True)
                    break
                if any(_has(ws, p) for p in weak):
                    out[j] = _Role(role, side, False)
                    break
        else:
            for role, phrases in _CENTRAL:
                if any(_has(ws, p) for p in phrases):
                    out[j] = _Role(role, None, True)
                    break
    return out


def _chain(skeleton: Skeleton, candidates: list[int]) -> list[int]:
    """The candidates on one root-to-tip path: the longest such path, root first."""
    depth = skeleton.depths
    best: list[int] = []
    for tip in candidates:
        path = [c for c in candidates if c == tip or is_ancestor(skeleton.parents, c, tip)]
        if len(path) > len(best):
            best = path
    return sorted(best, key=lambda c: depth[c])


def _pick_sided(skeleton: Skeleton, candidates: list[int], roles: dict[int, _Role]) -> int:
    """One joint of a sided role: strong names first, then the deepest."""
    depth = skeleton.depths
    return max(candidates, key=lambda c: (roles[c].strong, depth[c], -c))


def _slots(skeleton: Skeleton) -> dict[tuple[str, str | None], list[int]]:
    """``{(role, side): joints}``: one joint per sided role, chains for central roles."""
    roles = joint_roles(skeleton)
    groups: dict[tuple[str, str | None], list[int]] = {}
    for j, role in roles.items():
        groups.setdefault((role.role, role.side), []).append(j)
    slots: dict[tuple[str, str | None], list[int]] = {}
    depth = skeleton.depths
    for key, joints in groups.items():
        role, side = key
        if side is not None:
            slots[key] = [_pick_sided(skeleton, joints, roles)]
        elif role == "hips":
            slots[key] = [min(joints, key=lambda c: (depth[c], c))]
        elif role == "head":
            slots[key] = [min(joints, key=lambda c: (depth[c], c))]
        else:
            slots[key] = _chain(skeleton, joints)
    neck = slots.get(("neck", None), [])
    if ("head", None) not in slots and len(neck) > 1:
        slots[("head", None)] = [neck[-1]]
        slots[("neck", None)] = neck[:-1]
    return slots


def _pair_chain(source: list[int], target: list[int]) -> list[tuple[int, int]]:
    """``(target, source)`` pairs of two chains, end to end and evenly in between."""
    m, n = len(source), len(target)
    if m == 0 or n == 0:
        return []
    if n == 1:
        return [(target[0], source[0])]
    if m == 1:
        return [(target[0], source[0])]
    if m >= n:
        return [(target[k], source[round(k * (m - 1) / (n - 1))]) for k in range(n)]
    return [(target[round(k * (n - 1) / (m - 1))], source[k]) for k in range(m)]


def auto_map(source_skeleton: Skeleton, target_skeleton: Skeleton) -> dict[str, str]:
    """``{target joint: source joint}`` from names (rules in the module docstring).

    Args:
        source_skeleton: The skeleton whose clip is retargeted.
        target_skeleton: The skeleton that will play it.

    Returns:
        Target joint names mapped to source joint names, in target joint order; a source
        joint plays at most one target joint.
    """
    src, dst = _slots(source_skeleton), _slots(target_skeleton)
    pairs: list[tuple[int, int]] = []
    for key, targets in dst.items():
        if key in src:
            pairs.extend(_pair_chain(src[key], targets))
    # joints no role rule pairs but that carry the same name in both skeletons (fingers,
    # props, the joints of a skeleton retargeted onto a copy of itself) map to each other
    taken_t, taken_s = {t for t, _ in pairs}, {s for _, s in pairs}
    source_index = {name: k for k, name in enumerate(source_skeleton.names)}
    for t, name in enumerate(target_skeleton.names):
        s = source_index.get(name)
        if t not in taken_t and s is not None and s not in taken_s:
            pairs.append((t, s))
    pairs.sort()
    return {target_skeleton.names[t]: source_skeleton.names[s] for t, s in pairs}


def load_joint_map(path: str | os.PathLike) -> dict[str, str]:
    """A joint map from TOML: ``[joints]`` table of ``target = "source"`` strings.

    Raises:
        MotionError: For an unreadable file, bad TOML, a missing ``[joints]`` table or a
            value that is not a string (the message names the file and the key).
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise MotionError(f"{path}: cannot read joint map: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MotionError(f"{path}: not valid TOML: {exc}") from None
    joints = data.get("joints")
    if not isinstance(joints, dict):
        raise MotionError(f"{path}: needs a [joints] table of target = \"source\" names")
    for key, value in joints.items():
        if not isinstance(value, str):
            raise MotionError(f"{path}: [joints] {key} must be a source joint name (a string), "
                              f"got {value!r}")
    return dict(joints)


@dataclass
class JointMapping:
    """A joint map and what it leaves out.

    Attributes:
        mapped: ``{target joint: source joint}`` in target joint order.
        unmapped_target: ``{target joint: reason}`` for the target joints left out.
        unmapped_source: ``{source joint: reason}`` for the source joints left out.
        overrides: The map file's entries (``{}`` without one).
    """

    mapped: dict[str, str]
    unmapped_target: dict[str, str] = field(default_factory=dict)
    unmapped_source: dict[str, str] = field(default_factory=dict)
    overrides: dict[str, str] = field(default_factory=dict)

    def report(self) -> dict:
        """The JSON-ready report: ``mapped``, ``unmapped_target``, ``unmapped_source``."""
        return {"mapped": dict(self.mapped), "unmapped_target": dict(self.unmapped_target),
                "unmapped_source": dict(self.unmapped_source)}


def map_joints(source: Skeleton, target: Skeleton, overrides: dict[str, str] | None = None,
               *, automatic: bool = True, where: str = "joint map") -> JointMapping:
    """The joint map of a retarget: automatic (:func:`auto_map`) with ``overrides`` on top.

    Args:
        source: The source skeleton.
        target: The target skeleton.
        overrides: ``{target joint: source joint}``; an empty source name unmaps the target
            joint.
        automatic: Start from :func:`auto_map` (else only ``overrides``).
        where: What the overrides came from (a file name), for error messages.

    Raises:
        MotionError: For an override naming a joint the skeletons lack, or two target joints
            mapped to one source joint.
    """
    overrides = dict(overrides or {})
    mapped = auto_map(source, target) if automatic else {}
    tnames, snames = set(target.names), set(source.names)
    for t, s in overrides.items():
        if t not in tnames:
            raise MotionError(f"{where}: target joint {t!r} is not in the target skeleton")
        if s and s not in snames:
            raise MotionError(f"{where}: source joint {s!r} (for {t!r}) is not in the source "
                              "skeleton")
    given: dict[str, str] = {}
    for t, s in overrides.items():
        if s and s in given:
            raise MotionError(f"{where}: source joint {s!r} is mapped to both {given[s]!r} and "
                              f"{t!r}")
        given[s] = t
    for t, s in overrides.items():  # an override frees its source from other target joints
        for other in [k for k, v in mapped.items() if v == s and k != t]:
            del mapped[other]
        if s:
            mapped[t] = s
        else:
            mapped.pop(t, None)
    mapped = {n: mapped[n] for n in target.names if n in mapped}
    t_roles, s_roles = joint_roles(target), joint_roles(source)
    unmapped_target = _unmapped(target, set(mapped), t_roles, s_roles, "source")
    for name in unmapped_target:
        if name in overrides:
            unmapped_target[name] = "unmapped by the map file"
    unmapped_source = _unmapped(source, set(mapped.values()), s_roles, t_roles, "target")
    return JointMapping(mapped, unmapped_target, unmapped_source, overrides)


def _unmapped(skeleton: Skeleton, used: set[str], roles: dict[int, _Role],
              other_roles: dict[int, _Role], other: str) -> dict[str, str]:
    """``{joint: reason}`` for the joints of ``skeleton`` not in ``used``."""
    other_keys = {(r.role, r.side) for r in other_roles.values()}
    out = {}
    for j, name in enumerate(skeleton.names):
        if name in used:
            continue
        if j not in roles:
            out[name] = "no naming rule matches"
        elif (roles[j].role, roles[j].side) not in other_keys:
            out[name] = f"the {other} has no {_role_text(roles[j])} joint"
        else:
            out[name] = f"another joint plays the {_role_text(roles[j])} (chain or tie)"
    return out


def _role_text(role: _Role) -> str:
    side = {"L": "left ", "R": "right "}.get(role.side or "", "")
    return f"{side}{role.role}"
