"""Automatic joint maps (warpskin.motion.auto_map): naming styles, sides, chains, ties."""

from __future__ import annotations

import numpy as np
import pytest

from warpskin.motion import auto_map, load_joint_map, map_joints
from warpskin.motion.errors import MotionError
from warpskin.motion.mapping import joint_roles, words
from warpskin.skeleton import Skeleton

#: A humanoid in generic roles: (role, parent role, position); ``*`` is replaced by the side.
LAYOUT = [
    ("hips", None, (0, 1, 0)),
    ("spine1", "hips", (0, 1.1, 0)), ("spine2", "spine1", (0, 1.2, 0)),
    ("spine3", "spine2", (0, 1.3, 0)),
    ("neck", "spine3", (0, 1.5, 0)), ("head", "neck", (0, 1.6, 0)),
    ("shoulder*", "spine3", (0.1, 1.45, 0)), ("arm*", "shoulder*", (0.2, 1.45, 0)),
    ("forearm*", "arm*", (0.45, 1.45, 0)), ("hand*", "forearm*", (0.7, 1.45, 0)),
    ("thigh*", "hips", (0.1, 0.95, 0)), ("shin*", "thigh*", (0.1, 0.5, 0)),
    ("foot*", "shin*", (0.1, 0.05, 0)), ("toe*", "foot*", (0.1, 0.0, 0.1)),
]

STYLES = {
    "unreal": {"hips": "pelvis", "spine1": "spine_01", "spine2": "spine_02",
               "spine3": "spine_03", "neck": "neck_01", "head": "head",
               "shoulder*": "clavicle_*", "arm*": "upperarm_*", "forearm*": "lowerarm_*",
               "hand*": "hand_*", "thigh*": "thigh_*", "shin*": "calf_*", "foot*": "foot_*",
               "toe*": "ball_*", "sides": ("l", "r")},
    "mixamo": {"hips": "mixamorig_Hips", "spine1": "mixamorig_Spine",
               "spine2": "mixamorig_Spine1", "spine3": "mixamorig_Spine2",
               "neck": "mixamorig_Neck", "head": "mixamorig_Head",
               "shoulder*": "mixamorig_*Shoulder", "arm*": "mixamorig_*Arm",
               "forearm*": "mixamorig_*ForeArm", "hand*": "mixamorig_*Hand",
               "thigh*": "mixamorig_*UpLeg", "shin*": "mixamorig_*Leg",
               "foot*": "mixamorig_*Foot", "toe*": "mixamorig_*ToeBase",
               "sides": ("Left", "Right")},
    "blender": {"hips": "hips", "spine1": "spine", "spine2": "spine_001", "spine3": "chest",
                "neck": "neck", "head": "head", "shoulder*": "shoulder_*",
                "arm*": "upper_arm_*", "forearm*": "forearm_*", "hand*": "hand_*",
                "thigh*": "thigh_*", "shin*": "shin_*", "foot*": "foot_*", "toe*": "toe_*",
                "sides": ("L", "R")},
}


def humanoid(style: str) -> Skeleton:
    table = STYLES[style]
    names, parents, positions = [], [], []

    def name_of(role, side):
        base = table[role]
        return base.replace("*", side) if "*" in role else base

    for role, parent, pos in LAYOUT:
        for k, side in enumerate(table["sides"] if "*" in role else (None,)):
            names.append(name_of(role, side))
            parents.append(None if parent is None else
                           name_of(parent, side if "*" in parent else None))
            x = pos[0] * (1 if k == 0 else -1)
            positions.append((x, pos[1], pos[2]))
    return Skeleton.from_positions(names, parents, np.array(positions, float))


@pytest.mark.parametrize("source", sorted(STYLES))
@pytest.mark.parametrize("target", sorted(STYLES))
def test_every_style_maps_onto_every_other(source, target):
    mapped = auto_map(humanoid(source), humanoid(target))
    expected = {}
    s, t = STYLES[source], STYLES[target]
    for role, _, _ in LAYOUT:
        if "*" in role:
            for ks, kt in zip(s["sides"], t["sides"], strict=True):
                expected[t[role].replace("*", kt)] = s[role].replace("*", ks)
        else:
            expected[t[role]] = s[role]
    assert mapped == expected


def test_words_and_sides():
    assert words("LeftUpLeg") == ["left", "up", "leg"]
    assert words("LHipJoint") == ["l", "hip", "joint"]
    assert words("B_Hip_Left") == ["b", "hip", "left"]
    assert words("mixamorig_LeftForeArm") == ["mixamorig", "left", "fore", "arm"]
    skel = Skeleton.from_positions(
        ["B_Root_Pelvis_L", "thigh_L", "thigh_R", "LHipJoint", "RHipJoint"],
        [None, 0, 0, 0, 0], np.zeros((5, 3)))
    roles = joint_roles(skel)
    assert roles[0].role == "hips" and roles[0].side is None  # no _R twin: not a side
    assert (roles[1].role, roles[1].side, roles[2].side) == ("upleg", "L", "R")
    assert (roles[3].role, roles[3].side, roles[3].strong) == ("upleg", "L", False)


def test_strong_names_beat_a_sided_hip():
    # CMU: LHipJoint (a sided "hip": weak) above LeftUpLeg (strong) -> LeftUpLeg is the thigh
    src = Skeleton.from_positions(["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "RHipJoint"],
                                  [None, 0, 1, 2, 0], np.zeros((5, 3)))
    dst = Skeleton.from_positions(["pelvis", "thigh_l", "calf_left", "thigh_r"],
                                  [None, 0, 1, 0], np.zeros((4, 3)))
    # a lone "l" is a side only with its mirrored twin: thigh_l has thigh_r, calf_l would not
    assert auto_map(src, dst) == {"pelvis": "Hips", "thigh_l": "LeftUpLeg",
                                  "calf_left": "LeftLeg", "thigh_r": "RHipJoint"}


def test_chains_of_other_lengths_pair_end_to_end():
    def chain(names):
        return Skeleton.from_positions(names, [None] + list(range(len(names) - 1)),
                                       np.arange(len(names) * 3, dtype=float).reshape(-1, 3))

    three = chain(["Hips", "Spine", "Spine1", "Spine2", "Neck", "Head"])
    five = chain(["pelvis", "spine_01", "spine_02", "spine_03", "spine_04", "spine_05", "neck",
                  "head"])
    m = auto_map(three, five)
    assert m["spine_01"] == "Spine" and m["spine_05"] == "Spine2" and m["spine_03"] == "Spine1"
    assert "spine_02" not in m and "spine_04" not in m
    back = auto_map(five, three)
    assert back == {"Hips": "pelvis", "Spine": "spine_01", "Spine1": "spine_03",
                    "Spine2": "spine_05", "Neck": "neck", "Head": "head"}


def test_neck_chain_without_head_gives_its_last_joint_the_head():
    src = Skeleton.from_positions(["Hips", "Neck", "Head"], [None, 0, 1], np.zeros((3, 3)))
    dst = Skeleton.from_positions(["pelvis", "Neck_Root", "Neck"], [None, 0, 1], np.zeros((3, 3)))
    assert auto_map(src, dst) == {"pelvis": "Hips", "Neck_Root": "Neck", "Neck": "Head"}


def test_map_file_and_duplicates(tmp_path):
    src, dst = humanoid("mixamo"), humanoid("unreal")
    path = tmp_path / "m.toml"
    path.write_text('[joints]\nhead = "mixamorig_Neck"\nneck_01 = ""\n')
    overrides = load_joint_map(path)
    mapping = map_joints(src, dst, overrides, where=str(path))
    assert mapping.mapped["head"] == "mixamorig_Neck" and "neck_01" not in mapping.mapped
    assert mapping.unmapped_target["neck_01"] == "unmapped by the map file"
    assert mapping.unmapped_source["mixamorig_Head"].startswith("another joint plays the head")
    with pytest.raises(MotionError, match="mapped to both"):
        map_joints(src, dst, {"head": "mixamorig_Hips", "pelvis": "mixamorig_Hips"},
                   automatic=False)
    path.write_text("[other]\n")
    with pytest.raises(MotionError, match=r"needs a \[joints\] table"):
        load_joint_map(path)
    with pytest.raises(MotionError, match="cannot read"):
        load_joint_map(tmp_path / "missing.toml")


def test_joints_no_rule_pairs_map_by_the_same_name():
    # fingers and a prop carry no role; on a copy of the skeleton they map to themselves
    names = ["hips", "spine", "hand_l", "LThumb", "LFingers", "sword", "hand_r", "RThumb"]
    parents = [None, "hips", "spine", "hand_l", "hand_l", "hand_r", "spine", "hand_r"]
    positions = np.array([(0, 1, 0), (0, 1.3, 0), (0.5, 1.4, 0), (0.55, 1.45, 0),
                          (0.6, 1.4, 0), (-0.6, 1.4, 0), (-0.5, 1.4, 0), (-0.55, 1.45, 0)])
    skeleton = Skeleton.from_positions(names, parents, positions)
    assert "LThumb" not in {skeleton.names[j] for j in joint_roles(skeleton)}
    assert auto_map(skeleton, skeleton) == {n: n for n in names}
    # role pairs come first: a same-named joint taken by a role is not paired twice (the
    # target's pelvis plays the source's hips; the target's prop called "hips" stays free)
    target_names = ["pelvis", "spine", "hand_l", "LThumb", "LFingers", "sword", "hand_r",
                    "hips"]
    target_parents = [None, "pelvis", "spine", "hand_l", "hand_l", "hand_r", "spine",
                      "hand_r"]
    target = Skeleton.from_positions(target_names, target_parents, positions)
    mapped = auto_map(skeleton, target)
    assert mapped["pelvis"] == "hips" and "hips" not in mapped
    assert mapped["LThumb"] == "LThumb" and mapped["sword"] == "sword"
