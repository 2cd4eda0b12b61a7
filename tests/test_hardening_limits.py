"""Sizes a rig file cannot blow up: deep skeletons (UsdSkel joint paths), clips too long to bake.

Each file is crafted here (``gltf_builder`` for glTF, text for BVH): a small valid rig with one
thing made huge. The bake refuses in one line naming the file and the limit, before writing.
"""

from __future__ import annotations

import shutil
from collections import namedtuple

import numpy as np
import pytest
from gltf_builder import GltfBuilder
from pxr import Usd, UsdGeom, UsdSkel

from warpskin.cli import main
from warpskin.skeleton import MAX_JOINT_PATH_DEPTH
from warpskin.timeline import MAX_FRAMES


def run(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_line_error(code: int, err: str, *needles: str) -> None:
    lines = [line for line in err.splitlines() if not line.startswith("warpskin: warning")]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("warpskin: error: "), err
    for needle in needles:
        assert needle in lines[0], lines[0]


def chain_glb(path, joints: int, *, duration: float = 1.0):
    """A chain of ``joints`` joints 1 mm apart up +y, a triangle on its first and last joints.

    The clip ``bend`` turns the root 0.1 rad about z over ``duration`` seconds.
    """
    b = GltfBuilder()
    nodes, parent = [], None
    for k in range(joints):
        parent = b.node(f"j{k}", parent=parent, translation=(0.0, 0.001 if k else 0.0, 0.0))
        nodes.append(parent)
    inverse_bind = np.repeat(np.eye(4)[None], joints, axis=0)
    inverse_bind[:, 1, 3] = -0.001 * np.arange(joints)
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    index = np.array([[0, 0, 0, 0], [joints - 1, 0, 0, 0], [joints - 1, 0, 0, 0]])
    weight = np.array([[1.0, 0, 0, 0]] * 3)
    mesh = b.mesh(points, [[0, 1, 2]], joints=[index], weights=[weight])
    b.node("body", mesh=mesh, skin=b.skin(nodes, inverse_bind))
    turn = [[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, np.sin(0.05), np.cos(0.05)]]
    b.animation([(nodes[0], "rotation", [0.0, duration], turn, "LINEAR")], name="bend")
    return b.write(path)


def chain_bvh(path, joints: int, *, frames: int = 2, frame_time: float = 1 / 30):
    """A BVH chain of ``joints`` joints, each with 3 rotation channels."""
    lines = ["HIERARCHY"]
    for k in range(joints):
        lines += [f"{'ROOT' if k == 0 else 'JOINT'} j{k}", "{", "OFFSET 0 1 0",
                  "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * joints
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {frame_time!r}"]
    lines += [" ".join(["1.0"] * (3 * joints))] * frames
    path.write_text("\n".join(lines) + "\n")
    return path


# -- item 3: skeletons deeper than UsdSkel's joint paths allow ----------------------------------

@pytest.mark.parametrize("fmt", [None, "skel", "both"])
def test_a_chain_deeper_than_the_joint_path_limit_is_refused_for_skel_output(tmp_path, capsys,
                                                                              fmt):
    rig = chain_glb(tmp_path / "deep.glb", MAX_JOINT_PATH_DEPTH + 2)
    out = tmp_path / "deep.usdc"
    args = ["bake", str(rig), "-o", str(out), "--no-progress", "--frames", "2"]
    code, _, err = run(capsys, *args, *(["--format", fmt] if fmt else []))
    assert_one_line_error(code, err, str(rig), f"j{MAX_JOINT_PATH_DEPTH + 1}",
                          f"depth {MAX_JOINT_PATH_DEPTH + 1}", f"at most {MAX_JOINT_PATH_DEPTH}",
                          "--format points")
    assert not out.exists()


def test_the_same_chain_bakes_its_point_cache(tmp_path, capsys):
    rig = chain_glb(tmp_path / "deep.glb", MAX_JOINT_PATH_DEPTH + 2)
    out = tmp_path / "deep.usdc"
    code, _, err = run(capsys, "bake", str(rig), "-o", str(out), "--no-progress", "--frames", "2",
                       "--fps", "1", "--format", "points")
    assert code == 0, err
    stage = Usd.Stage.Open(str(out))
    (mesh,) = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    # the last joint is 1 mm × (J - 1) up the chain, turned 0.1 rad about z at the root
    turned = mesh.GetPointsAttr().Get(1)
    c, s = np.cos(0.1), np.sin(0.1)
    expected = np.array([[0, 0, 0], [c, s, 0], [-s, c, 0]])
    np.testing.assert_allclose(np.array(turned), expected, atol=1e-4)


def test_a_bvh_deeper_than_the_joint_path_limit_is_refused(tmp_path, capsys):
    rig = chain_bvh(tmp_path / "deep.bvh", MAX_JOINT_PATH_DEPTH + 2)
    out = tmp_path / "deep.usda"
    code, _, err = run(capsys, "bake", str(rig), "-o", str(out), "--no-progress")
    assert_one_line_error(code, err, str(rig), f"at most {MAX_JOINT_PATH_DEPTH}")
    assert not out.exists()


def test_a_chain_at_the_joint_path_limit_still_bakes_a_rig(tmp_path, capsys):
    rig = chain_bvh(tmp_path / "limit.bvh", MAX_JOINT_PATH_DEPTH + 1)
    out = tmp_path / "limit.usdc"
    code, _, err = run(capsys, "bake", str(rig), "-o", str(out), "--no-progress")
    assert code == 0, err
    stage = Usd.Stage.Open(str(out))
    (skeleton,) = [UsdSkel.Skeleton(p) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]
    paths = skeleton.GetJointsAttr().Get()
    assert len(paths) == MAX_JOINT_PATH_DEPTH + 1
    assert paths[-1] == "/".join(f"j{k}" for k in range(MAX_JOINT_PATH_DEPTH + 1))


# -- item 4: a clip's default frame count goes through the --frames limit and the disk check ----

WEEK = 7 * 24 * 3600.0


def test_the_default_frames_of_a_week_long_clip_are_refused(tmp_path, capsys):
    rig = chain_glb(tmp_path / "week.glb", 3, duration=WEEK)
    out = tmp_path / "week.usdc"
    code, _, err = run(capsys, "bake", str(rig), "-o", str(out), "--no-progress")
    frames = int(round(WEEK * 24)) + 1
    assert_one_line_error(code, err, str(rig), "'bend'", f"{frames} frames",
                          f"at most {MAX_FRAMES}", "--frames")
    assert not out.exists()


def test_the_default_frames_of_a_long_motion_are_refused(tmp_path, capsys):
    rig = chain_bvh(tmp_path / "week.bvh", 2, frames=2, frame_time=WEEK / 2)
    out = tmp_path / "week.usdc"
    code, _, err = run(capsys, "bake", str(rig), "-o", str(out), "--no-progress", "--fps", "60")
    assert_one_line_error(code, err, str(rig), f"{int(round(WEEK / 2 * 60)) + 1} frames",
                          f"at most {MAX_FRAMES}")
    assert not out.exists()


Usage = namedtuple("Usage", "total used free")


def test_the_default_frames_of_a_motion_go_through_the_disk_estimate(tmp_path, capsys,
                                                                     monkeypatch):
    rig = chain_bvh(tmp_path / "long.bvh", 20, frames=2, frame_time=1200.0)  # 20 minutes
    out = tmp_path / "long.usda"
    monkeypatch.setattr(shutil, "disk_usage", lambda path: Usage(10**9, 10**9 - 10**6, 10**6))
    code, _, err = run(capsys, "bake", str(rig), "-o", str(out), "--no-progress", "--fps", "30")
    assert_one_line_error(code, err, str(out), f"{1200 * 30 + 1} frames of 20 joints",
                          "1.0 MB free")
    assert not out.exists()


def test_clip_timeline_applies_the_frame_limit_to_given_and_default_counts():
    from warpskin.animation import SkeletonAnimation
    from warpskin.character import CharacterError, Clip
    from warpskin.skeleton import Skeleton

    skeleton = Skeleton(["a"], [None], np.eye(4)[None])
    clip = Clip("long", SkeletonAnimation(skeleton, time_unit="seconds"), WEEK)
    with pytest.raises(CharacterError, match=r"clip 'long' lasts 604800 s: 14515201 frames at "
                                             r"24 fps, .*at most 10000000"):
        clip.timeline(24)
    for frames in (MAX_FRAMES + 1, float(MAX_FRAMES + 1), np.int64(MAX_FRAMES + 1)):
        with pytest.raises(CharacterError, match=f"at most {MAX_FRAMES}"):
            clip.timeline(24, frames)
    assert clip.timeline(24, MAX_FRAMES).frame_count == MAX_FRAMES
    assert clip.timeline(1 / 60).frame_count == 10081  # a week at one frame a minute
    infinite = Clip("endless", SkeletonAnimation(skeleton, time_unit="seconds"), float("inf"))
    with pytest.raises(CharacterError, match="'endless' lasts inf s: no end"):
        infinite.timeline(24)


# -- item 3: a take longer than a default bake (the 200 MB motion-capture take) -----------------

def test_a_clip_longer_than_the_default_take_is_refused_until_frames_asks(tmp_path, capsys):
    from warpskin.cli.bake import DEFAULT_TAKE_FRAMES

    # two frames a minute apart: 60 s, so 60,001 frames at 1000 fps by default
    rig = chain_bvh(tmp_path / "take.bvh", 3, frames=2, frame_time=60.0)
    out = tmp_path / "take.usdc"
    code, _, err = run(capsys, "bake", str(rig), "-o", str(out), "--no-progress",
                       "--fps", "1000")
    assert_one_line_error(code, err, str(rig), "'take'", "60001 frames at 1000 fps",
                          f"over the {DEFAULT_TAKE_FRAMES} frames", "--frames 60001")
    assert not out.exists()
    # asked for: baked (a part of it here, to keep the test short); a lower rate fits too
    code, _, err = run(capsys, "bake", str(rig), "-o", str(out), "--no-progress",
                       "--fps", "1000", "--frames", "120")
    assert code == 0, err
    assert Usd.Stage.Open(str(out)).GetEndTimeCode() == 119
    code, _, err = run(capsys, "bake", str(rig), "-o", str(out), "--no-progress", "--fps", "30")
    assert code == 0, err
    assert Usd.Stage.Open(str(out)).GetEndTimeCode() == 1800


def test_retargeting_a_clip_longer_than_the_default_take_is_refused(tmp_path, capsys):
    motion = chain_bvh(tmp_path / "take.bvh", 3, frames=2, frame_time=60.0)
    onto = chain_bvh(tmp_path / "onto.bvh", 3)
    out = tmp_path / "onto.usdc"
    code, _, err = run(capsys, "retarget", str(motion), "--onto", str(onto), "-o", str(out),
                       "--fps", "1000")
    assert_one_line_error(code, err, str(motion), "60001 frames at 1000 fps", "--frames 60001")
    assert not out.exists()
