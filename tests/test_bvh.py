"""BVH import: hierarchy, channels in any order, End Site, motion, errors; the CMU file."""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest
from conftest import SHARED_DATA, shared_file
from pxr import Usd, UsdGeom, UsdSkel

from warpskin.character import CharacterError
from warpskin.importers import load_character
from warpskin.importers.bvh import load_bvh, sanitize_names
from warpskin.usd import validate_file
from warpskin.usd.skel_only import write_skeleton_animation

CMU = SHARED_DATA / "rigged" / "cmu_01_01.bvh"
ORDERS = ["".join(p) for p in itertools.permutations("XYZ")]


def rot(axis: str, degrees: float) -> np.ndarray:
    """(4, 4) rotation about one axis, column vectors (written out by hand)."""
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    m = np.eye(4)
    i, j = {"X": (1, 2), "Y": (2, 0), "Z": (0, 1)}[axis]
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def trans(v) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = v
    return m


# A three-joint arm: root with 6 channels (positions first), a 6-channel elbow whose positions
# and rotations interleave, a 3-channel hand in another order, and an End Site.
OFFSETS = {"root": (1.0, 2.0, 0.5), "elbow": (0.0, 3.0, 0.0), "hand": (0.5, 1.5, -0.25)}
END = (0.0, 0.75, 0.0)


def arm_channels(order: str) -> dict[str, list[str]]:
    rotations = [f"{a}rotation" for a in order]
    return {
        "root": ["Xposition", "Yposition", "Zposition", *rotations],
        "elbow": [rotations[0], "Zposition", rotations[1], "Xposition", rotations[2],
                  "Yposition"],
        "hand": [f"{a}rotation" for a in reversed(order)],
    }


def arm_frames(frames: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.round(rng.uniform(-170, 170, (frames, 15)), 4)


def arm_text(order: str, data: np.ndarray, frame_time: str = "0.033333") -> str:
    ch = arm_channels(order)
    lines = [
        "HIERARCHY",
        "ROOT root",
        "{",
        "  OFFSET {:g} {:g} {:g}".format(*OFFSETS["root"]),
        f"  CHANNELS 6 {' '.join(ch['root'])}",
        "  JOINT elbow",
        "  {",
        "    OFFSET {:g} {:g} {:g}".format(*OFFSETS["elbow"]),
        f"    CHANNELS 6 {' '.join(ch['elbow'])}",
        "    JOINT hand",
        "    {",
        "      OFFSET {:g} {:g} {:g}".format(*OFFSETS["hand"]),
        f"      CHANNELS 3 {' '.join(ch['hand'])}",
        "      End Site",
        "      {",
        "        OFFSET {:g} {:g} {:g}".format(*END),
        "      }",
        "    }",
        "  }",
        "}",
        "MOTION",
        f"Frames: {len(data)}",
        f"Frame Time: {frame_time}",
    ]
    lines += [" ".join(f"{v:.4f}" for v in row) for row in data]
    return "\n".join(lines) + "\n"


def reference_world(order: str, row: np.ndarray) -> dict[str, np.ndarray]:
    """World matrices of the arm's joints for one frame, built from the channel lists."""
    world = {}
    parent = np.eye(4)
    column = 0
    for joint, channels in arm_channels(order).items():
        values = row[column : column + len(channels)]
        column += len(channels)
        position = np.array(OFFSETS[joint], dtype=float)
        rotation = np.eye(4)
        for name, v in zip(channels, values, strict=True):
            if name.endswith("position"):
                position["XYZ".index(name[0])] += v
            else:
                rotation = rotation @ rot(name[0], v)  # listed order: R = R1 · R2 · R3
        world[joint] = parent @ trans(position) @ rotation
        parent = world[joint]
    return world


@pytest.mark.parametrize("order", ORDERS)
def test_forward_kinematics_match_the_matrices_of_the_text(tmp_path, order):
    data = arm_frames(5, seed=len(order) + ORDERS.index(order))
    path = tmp_path / f"arm_{order}.bvh"
    path.write_text(arm_text(order, data))
    character = load_bvh(path)
    skeleton = character.skeleton
    assert skeleton.names == ("root", "elbow", "hand") and character.meshes == []
    clip = character.clips[0]
    assert clip.name == f"arm_{order}" and clip.frame_rate == 30.0  # 1 / 0.033333, snapped
    assert clip.duration == pytest.approx(4 / 30.0)
    assert character.end_sites.keys() == {"hand"}
    np.testing.assert_allclose(character.end_sites["hand"], END)
    np.testing.assert_allclose(skeleton.bind_positions,
                               np.cumsum([OFFSETS[n] for n in skeleton.names], axis=0))
    for frame in range(len(data)):
        world = skeleton.world_transforms(clip.animation.sample_local(frame / 30.0))
        expected = reference_world(order, data[frame])
        for k, name in enumerate(skeleton.names):
            np.testing.assert_allclose(world[k], expected[name], atol=1e-9,
                                       err_msg=f"{order} frame {frame} {name}")
    # the orders really differ: the same numbers under another order give another pose
    other = ORDERS[(ORDERS.index(order) + 1) % 6]
    assert np.abs(reference_world(other, data[1])["hand"]
                  - reference_world(order, data[1])["hand"]).max() > 1e-3


def test_several_roots_joints_without_channels_and_braces_on_the_line(tmp_path):
    text = """HIERARCHY
ROOT a
{
OFFSET 0 0 0
CHANNELS 3 Zrotation Xrotation Yrotation
JOINT still {
OFFSET 1 0 0
CHANNELS 0
End Site {
OFFSET 0 1 0
}
}
}
ROOT b
{
OFFSET 5 0 0
CHANNELS 3 Xposition Yposition Zposition
}
MOTION
Frames: 2
Frame Time: 0.1
0 0 90 1 2 3
90 0 0 -1 -2 -3
"""
    path = tmp_path / "two.bvh"
    path.write_text(text)
    character = load_bvh(path)
    skel = character.skeleton
    assert skel.names == ("a", "still", "b") and skel.roots == [0, 2]
    np.testing.assert_array_equal(character.end_sites["still"], [0, 1, 0])
    clip = character.clips[0]
    assert clip.frame_rate == 10.0 and clip.duration == pytest.approx(0.1)
    w0 = skel.world_transforms(clip.animation.sample_local(0.0))
    np.testing.assert_allclose(w0[1], rot("Y", 90) @ trans((1, 0, 0)), atol=1e-12)
    np.testing.assert_allclose(w0[2][:3, 3], [6, 2, 3], atol=1e-12)
    w1 = skel.world_transforms(clip.animation.sample_local(0.1))
    np.testing.assert_allclose(w1[1], rot("Z", 90) @ trans((1, 0, 0)), atol=1e-12)
    np.testing.assert_allclose(w1[2][:3, 3], [4, -2, -3], atol=1e-12)


def test_names_are_sanitized_uniquely(tmp_path):
    assert sanitize_names(["mixamorig:Hips", "Left Arm", "Left:Arm", "3d", ""]) == [
        "mixamorig_Hips", "Left_Arm", "Left_Arm_2", "_3d", "_"]
    path = tmp_path / "names.bvh"
    path.write_text(arm_text("XYZ", arm_frames(2)).replace("JOINT elbow", "JOINT l:elbow")
                    .replace("ROOT root", "ROOT root joint"))
    character = load_bvh(path)
    assert character.skeleton.names == ("root_joint", "l_elbow", "hand")
    assert character.source_names == {"root_joint": "root joint", "l_elbow": "l:elbow"}


def cmu_reference() -> tuple[list[str], list[int], np.ndarray, list[list[str]], np.ndarray]:
    """A small independent reading of the CMU file: names, parents, offsets, channels, data."""
    names, parents, offsets, channels, stack = [], [], [], [], []
    lines = CMU.read_text().splitlines()
    motion = next(k for k, line in enumerate(lines) if line.strip() == "MOTION")
    in_end = False
    for line in lines[:motion]:
        words = line.split()
        if not words:
            continue
        if words[0] in ("ROOT", "JOINT"):
            names.append(words[1])
            parents.append(stack[-1] if stack else -1)
        elif words[0] == "End":
            in_end = True
        elif words[0] == "{" and not in_end:
            stack.append(len(names) - 1)
        elif words[0] == "}":
            if in_end:
                in_end = False
            else:
                stack.pop()
        elif words[0] == "OFFSET" and not in_end:
            offsets.append([float(w) for w in words[1:]])
        elif words[0] == "CHANNELS":
            channels.append(words[2:])
    data = np.loadtxt(lines[motion + 3 :])
    return names, parents, np.array(offsets), channels, data


def test_cmu_file_counts_and_poses():
    character = load_character(shared_file("rigged", CMU.name))
    assert character.joint_count == 31 and character.meshes == []
    clip = character.clips[0]
    assert clip.frame_rate == 120.0  # Frame Time: .0083333
    assert clip.duration == pytest.approx(2751 / 120.0)
    assert character.info() == {"joints": 31, "max_influences": 0,
                                "clips": [{"name": "cmu_01_01", "duration": clip.duration}],
                                "blend_shapes": []}
    assert len(character.end_sites) == 7
    names, parents, offsets, channels, data = cmu_reference()
    assert data.shape == (2752, 6 + 30 * 3)
    assert list(character.skeleton.names) == names  # already parent-before-child
    for frame in (0, 1, 977, 2751):
        row = data[frame]
        world = []
        column = 0
        for k, chans in enumerate(channels):
            local = trans(offsets[k])
            for name in chans:
                v = row[column]
                column += 1
                local = local @ (trans(np.eye(3)["XYZ".index(name[0])] * v)
                                 if name.endswith("position") else rot(name[0], v))
            world.append(local if parents[k] < 0 else world[parents[k]] @ local)
        got = character.skeleton.world_transforms(clip.animation.sample_local(frame / 120.0))
        np.testing.assert_allclose(got, np.stack(world), atol=1e-9, err_msg=f"frame {frame}")
    with pytest.raises(CharacterError, match="has no mesh"):
        character.scene()


BAD = [
    ("HIERARCHY\nROOT a\n{\nOFSET 0 0 0\n", 4, "unknown keyword 'OFSET'"),
    ("HIERARCHY\nROOT a\n{\nOFFSET 0 0\n", 4, "OFFSET needs 3 numbers, got 2"),
    ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Wrotation\n", 5,
     "unknown channel 'Wrotation' on joint 'a'"),
    ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation\n", 5,
     "CHANNELS 3 lists 2 channel names"),
    ("HIERARCHY\nROOT a\n{\nOFFSET 0 0 x\n", 4, "OFFSET: 'x' is not a number"),
    ("JUNK\n", 1, "expected HIERARCHY"),
]
HEAD = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 2 Xrotation Yrotation\n}\nMOTION\n"
BAD += [
    (HEAD + "Frames: 2\nFrame Time: 0.1\n1 2\n3\n", 11, "frame line has 1 values, expected 2"),
    (HEAD + "Frames: 2\nFrame Time: 0.1\n1 2\n3 y\n", 11, "'y' is not a number"),
    (HEAD + "Frames: 3\nFrame Time: 0.1\n1 2\n3 4\n", 12, "Frames: 3 but the file has 2"),
    (HEAD + "Frames: 1\nFrame Time: 0.1\n1 2\n3 4\n", 11, "Frames: 1 but the file has 2"),
    (HEAD + "Frames: 1\nFrame Time: 0\n1 2\n", 9, "Frame Time must be > 0"),
    (HEAD + "Frames: 1\nFrame Time: 0.1\n1 nan\n", 10, "non-finite"),
    (HEAD + "Frames 1\n", 8, "expected 'Frames: N'"),
    (HEAD.replace("}\nMOTION", "MOTION"), 6, "MOTION inside an open block"),
]


@pytest.mark.parametrize(("text", "line", "message"), BAD)
def test_errors_name_the_file_and_line(tmp_path, text, line, message):
    path = tmp_path / "bad.bvh"
    path.write_text(text)
    with pytest.raises(CharacterError, match=re.escape(f"{path}:{line}: ") + ".*"
                       + re.escape(message)):
        load_bvh(path)


def usd_joint_world(path, frame: int) -> np.ndarray:
    """``(J, 4, 4)`` column-vector world transforms OpenUSD computes from the written rig."""
    stage = Usd.Stage.Open(str(path))
    cache = UsdSkel.Cache()
    prim = stage.GetDefaultPrim().GetChild("rig")
    cache.Populate(UsdSkel.Root(prim), Usd.PrimDefaultPredicate)
    query = cache.GetSkelQuery(UsdSkel.Skeleton(prim.GetChild("skeleton")))
    return np.array([np.array(m).T for m in query.ComputeJointSkelTransforms(frame)])


def test_skeleton_only_usd_plays_the_bvh(tmp_path):
    order = "ZXY"
    data = arm_frames(4, seed=11)
    bvh = tmp_path / "arm.bvh"
    bvh.write_text(arm_text(order, data))
    character = load_character(bvh)
    out = tmp_path / "arm.usda"
    result = write_skeleton_animation(character, out, meters_per_unit=0.01)
    assert (result.format, result.frames, result.vertices, result.evaluated) == (
        "skel", 4, 0, False)
    assert out.is_file() and result.file_size == out.stat().st_size
    assert [i for i in validate_file(out) if i.severity == "error"] == []
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    assert stage.GetTimeCodesPerSecond() == 30.0 and stage.GetEndTimeCode() == 3.0
    assert stage.GetDefaultPrim().GetName() == "arm"
    bones = UsdGeom.BasisCurves(stage.GetPrimAtPath("/arm/rig/helpers/bones"))
    for frame in range(4):
        expected = reference_world(order, data[frame])
        world = usd_joint_world(out, frame)
        for k, name in enumerate(character.skeleton.names):
            np.testing.assert_allclose(world[k], expected[name], atol=2e-5)
        segments = np.asarray(bones.GetPointsAttr().Get(frame)).reshape(-1, 2, 3)
        assert len(segments) == 3  # root → elbow, elbow → hand, hand → End Site
        tip = expected["hand"] @ np.array([*END, 1.0])
        np.testing.assert_allclose(segments[-1], [expected["hand"][:3, 3], tip[:3]], atol=1e-5)
    # the same clip resampled at 60 fps: frame 2k is the file's frame k
    fast = write_skeleton_animation(character, tmp_path / "arm60.usdc", fps=60.0, bones=False)
    assert fast.frames == 7
    np.testing.assert_allclose(usd_joint_world(tmp_path / "arm60.usdc", 4),
                               np.stack(list(reference_world(order, data[2]).values())),
                               atol=2e-5)
    with pytest.raises(CharacterError, match="meters_per_unit must be a finite number > 0"):
        write_skeleton_animation(character, tmp_path / "x.usda", meters_per_unit=0)
    with pytest.raises(CharacterError, match="no clip named 'walk'; clips: 'arm'"):
        write_skeleton_animation(character, tmp_path / "x.usda", clip="walk")
    assert not (tmp_path / "x.usda").exists()
