"""Issue 22, items 3, 5, 8 (BVH): the frame block parsed by numpy once, values that fit
float32, a UTF-8 byte-order mark."""

from __future__ import annotations

import re

import numpy as np
import pytest
from test_bvh import arm_frames, arm_text
from test_hardening_importers_gltf import traced_peak

from warpskin.character import CharacterError
from warpskin.cli import main
from warpskin.importers.bvh import load_bvh


def chain_header(joints: int, frames: int) -> str:
    """A BVH chain of ``joints`` (CMU-like: 6 root channels, 3 per joint) at 120 fps, up to
    the first frame line (also used by ``tools/hostile_inputs.py``)."""
    lines = ["HIERARCHY", "ROOT j0", "{", "OFFSET 0 0 0",
             "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
    for j in range(1, joints):
        lines += [f"JOINT j{j}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * joints
    return "\n".join(lines) + f"\nMOTION\nFrames: {frames}\nFrame Time: 0.008333\n"


def _frames(character, count):
    """``(F, J, 4, 4)`` sampled local transforms at every frame."""
    clip = character.clips[0]
    rate = clip.frame_rate
    return np.stack([clip.animation.sample_local(f / rate) for f in range(count)])


def test_byte_order_mark_is_read(tmp_path):
    data = arm_frames(4)
    plain = tmp_path / "plain.bvh"
    plain.write_text(arm_text("ZXY", data))
    bom = tmp_path / "bom.bvh"
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    a, b = load_bvh(plain), load_bvh(bom)
    assert list(b.skeleton.names) == ["root", "elbow", "hand"]
    np.testing.assert_array_equal(_frames(a, 4), _frames(b, 4))


def test_line_endings_and_blank_lines_do_not_change_the_take(tmp_path):
    data = arm_frames(6, seed=3)
    text = arm_text("XYZ", data)
    unix = tmp_path / "unix.bvh"
    unix.write_text(text)
    head, _, body = text.partition("Frame Time: 0.033333\n")
    windows = tmp_path / "windows.bvh"
    windows.write_bytes((head + "Frame Time: 0.033333\n\n" + body.replace("\n", "  \n\n"))
                        .replace("\n", "\r\n").encode())
    mac = tmp_path / "mac.bvh"
    mac.write_bytes(text.replace("\n", "\r").encode())
    reference = _frames(load_bvh(unix), 6)
    for path in (windows, mac):
        np.testing.assert_array_equal(_frames(load_bvh(path), 6), reference)


def test_bad_frame_line_far_into_a_take_names_its_line(tmp_path):
    data = arm_frames(500, seed=1)
    text = arm_text("ZYX", data)
    lines = text.splitlines()
    first = next(k for k, line in enumerate(lines) if line.startswith("Frame Time")) + 1
    bad = first + 400  # 0-based index of frame 400
    lines[bad] = lines[bad].replace(" ", " abc ", 1)
    path = tmp_path / "far.bvh"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(CharacterError, match=re.escape(f"{path}:{bad + 1}: ")
                       + "frame line has 16 values, expected 15"):
        load_bvh(path)


def test_frame_block_is_not_split_into_python_strings(tmp_path):
    """Peak traced memory stays a small multiple of the parsed array (15 MB here); one Python
    string per value (the old parser) costs about 12 times it."""
    frames = 20_000
    rng = np.random.default_rng(5)
    joints = 31
    data = np.round(rng.uniform(-90, 90, (frames, 6 + 3 * (joints - 1))), 4)
    path = tmp_path / "long.bvh"
    with open(path, "w") as stream:
        stream.write(chain_header(joints, frames))
        np.savetxt(stream, data, fmt="%.4f")
    character, peak = traced_peak(load_bvh, path)
    assert character.joint_count == joints and character.clips[0].frame_rate == 120.0
    assert peak < 6 * data.nbytes, (peak, data.nbytes)
    got = character.clips[0].animation.sample_local(777 / 120.0)
    np.testing.assert_allclose(got[0, :3, 3], data[777, :3], atol=1e-12)


@pytest.mark.parametrize("where, message", [
    ("frame", r"frame line value 1e39 is beyond the float32 range"),
    ("offset", r"OFFSET: 0 1e39 0 is beyond the float32 range"),
])
def test_values_beyond_float32_are_refused_with_file_and_line(tmp_path, where, message):
    data = arm_frames(3)
    text = arm_text("ZXY", data)
    if where == "frame":
        lines = text.splitlines()
        lines[-2] = "1e39 " + lines[-2].split(" ", 1)[1]
        text = "\n".join(lines) + "\n"
        line = len(lines) - 1
    else:
        text = text.replace("OFFSET 0 3 0", "OFFSET 0 1e39 0")
        line = text.splitlines().index("    OFFSET 0 1e39 0") + 1
    path = tmp_path / "big.bvh"
    path.write_text(text)
    with pytest.raises(CharacterError, match=re.escape(f"{path}:{line}: ") + ".*" + message):
        load_bvh(path)


def test_offsets_adding_up_beyond_float32_are_refused(tmp_path):
    text = arm_text("ZXY", arm_frames(3))
    text = text.replace("OFFSET 0 3 0", "OFFSET 0 3e38 0").replace("OFFSET 0.5 1.5 -0.25",
                                                                    "OFFSET 0 3e38 0")
    path = tmp_path / "sum.bvh"
    path.write_text(text)
    with pytest.raises(CharacterError, match=r"sum\.bvh:\d+: joint 'hand': its OFFSETs add up "
                       r"to a rest position beyond the float32 range"):
        load_bvh(path)


def test_offset_plus_position_beyond_float32_is_refused(tmp_path):
    data = arm_frames(3)
    data[1, 0] = 2e38  # root Xposition, beside OFFSET x = 1 ... then elbow's
    text = arm_text("ZXY", data).replace("OFFSET 1 2 0.5", "OFFSET 2e38 2 0.5")
    path = tmp_path / "plus.bvh"
    path.write_text(text)
    with pytest.raises(CharacterError, match=r"plus\.bvh: joint 'root': OFFSET \+ position "
                       r"channels at frame 1 are beyond the float32 range"):
        load_bvh(path)


def test_bake_of_a_position_beyond_float32_is_one_line_and_writes_nothing(tmp_path, capsys):
    data = arm_frames(3)
    data[2, 1] = 1e39
    path = tmp_path / "inf.bvh"
    path.write_text(arm_text("ZXY", data))
    out = tmp_path / "inf.usda"
    assert main(["bake", str(path), "-o", str(out), "--format", "skel", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "float32" in err[0] and str(path) in err[0]
    assert not out.exists()
