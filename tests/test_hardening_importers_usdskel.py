"""Issue 22, items 5, 6, 7 (UsdSkel): crafted ``.usda`` rigs refused in one line naming the
file and the prim, or warned; each is a small valid rig (written here as text) with one thing
changed."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from warpskin.character import CharacterError, CharacterWarning
from warpskin.importers import load_character

JOINTS = '["root", "root/mid", "root/mid/tip"]'


def _matrix(t=(0.0, 0.0, 0.0), linear=None) -> str:
    """A USD ``matrix4d`` (row vectors: translation in the last row)."""
    m = np.eye(4) if linear is None else np.asarray(linear, float)
    m[3, :3] = t
    return "(" + ", ".join("(" + ", ".join(repr(float(x)) for x in row) + ")" for row in m) + ")"


def _matrices(ts) -> str:
    return "[" + ", ".join(_matrix(t) for t in ts) + "]"


def rig_text(*, joints=JOINTS, anim_joints=JOINTS, bind=None, rest=None, tcps="24",
             rotation_1="(1, 0, 0, 0)", geom_bind=None) -> str:
    """Three joints up +y and a strip of 10 points blending them, animated over 3 samples."""
    bind = bind or _matrices([(0, 0, 0), (0, 1, 0), (0, 2, 0)])
    rest = rest or _matrices([(0, 0, 0), (0, 1, 0), (0, 1, 0)])
    points = [(x, y, 0.0) for y in (0.0, 0.5, 1.0, 1.5, 2.0) for x in (0.0, 1.0)]
    indices, weights = [], []
    for _, y, _ in points:
        j = min(int(y), 1)
        f = y - j
        indices += [j, j + 1]
        weights += [1 - f, f]
    faces = []
    for r in range(4):
        faces += [2 * r, 2 * r + 1, 2 * r + 3, 2 * r + 2]
    geom = geom_bind or _matrix()
    turn = "(0.9238795, 0, 0, 0.38268343)"
    return f"""#usda 1.0
(
    defaultPrim = "Rig"
    timeCodesPerSecond = {tcps}
    upAxis = "Y"
)

def SkelRoot "Rig"
{{
    def Skeleton "Skel" (
        prepend apiSchemas = ["SkelBindingAPI"]
    )
    {{
        uniform token[] joints = {joints}
        uniform matrix4d[] bindTransforms = {bind}
        uniform matrix4d[] restTransforms = {rest}
        rel skel:animationSource = </Rig/Anim>
    }}

    def SkelAnimation "Anim"
    {{
        uniform token[] joints = {anim_joints}
        float3[] translations = [(0, 0, 0), (0, 1, 0), (0, 1, 0)]
        quatf[] rotations.timeSamples = {{
            0: [(1, 0, 0, 0), (1, 0, 0, 0), (1, 0, 0, 0)],
            1: [(1, 0, 0, 0), {rotation_1}, {turn}],
            2: [(1, 0, 0, 0), {turn}, (1, 0, 0, 0)],
        }}
        half3[] scales = [(1, 1, 1), (1, 1, 1), (1, 1, 1)]
    }}

    def Mesh "Strip" (
        prepend apiSchemas = ["SkelBindingAPI"]
    )
    {{
        point3f[] points = {[tuple(p) for p in points]}
        int[] faceVertexCounts = {[4] * 4}
        int[] faceVertexIndices = {faces}
        rel skel:skeleton = </Rig/Skel>
        int[] primvars:skel:jointIndices = {indices} (
            elementSize = 2
            interpolation = "vertex"
        )
        float[] primvars:skel:jointWeights = {weights} (
            elementSize = 2
            interpolation = "vertex"
        )
        matrix4d primvars:skel:geomBindTransform = {geom}
    }}
}}
"""


def _write(tmp_path, name, **options):
    path = tmp_path / name
    path.write_text(rig_text(**options))
    return path


def test_the_valid_rig_loads(tmp_path):
    character = load_character(_write(tmp_path, "ok.usda"))
    assert list(character.skeleton.names) == ["root", "mid", "tip"]
    assert len(character.clips) == 1 and len(character.meshes) == 1


# -- item 6 -------------------------------------------------------------------------------


def test_duplicate_joint_path_is_refused(tmp_path):
    joints = '["root", "root/mid", "root/mid"]'
    path = _write(tmp_path, "dup.usda", joints=joints, anim_joints=joints)
    with pytest.raises(CharacterError, match=r"dup\.usda: /Rig/Skel: joint path 'root/mid' is "
                       r"listed twice \(joints 1 and 2\)"):
        load_character(path)


@pytest.mark.parametrize("bad", ["root/mid/..", "../root", "root//mid", "root/./mid"])
def test_ill_formed_or_cyclic_joint_path_is_refused(tmp_path, bad, capfd):
    joints = f'["root", "root/mid", "{bad}"]'
    path = _write(tmp_path, "cycle.usda", joints=joints, anim_joints=joints)
    with pytest.raises(CharacterError, match=r"cycle\.usda: /Rig/Skel: joint 2 path "
                       + f"'{bad}'".replace(".", r"\.") + r" is not a relative prim path"):
        load_character(path)


def test_singular_geom_bind_transform_warns(tmp_path):
    flat = np.eye(4)
    flat[1, 1] = 0.0  # the mesh's y collapses
    path = _write(tmp_path, "flat.usda", geom_bind=_matrix(linear=flat))
    with pytest.warns(CharacterWarning, match=r"flat\.usda: /Rig/Strip: "
                      r"primvars:skel:geomBindTransform is singular"):
        load_character(path)


# -- item 7 -------------------------------------------------------------------------------


@pytest.mark.parametrize("rotation, what", [("(nan, 0, 0, 0)", "not finite"),
                                            ("(0, 0, 0, 0)", "a zero quaternion")])
def test_bad_animation_quaternion_is_refused_at_import(tmp_path, rotation, what):
    path = _write(tmp_path, "quat.usda", rotation_1=rotation)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy RuntimeWarning
        with pytest.raises(CharacterError, match=r"quat\.usda: /Rig/Anim: rotations of joint "
                           rf"'root/mid' at time code 1(\.0)? (is|are) {what}"):
            load_character(path)


def test_zero_time_codes_per_second_is_refused(tmp_path):
    path = _write(tmp_path, "rate.usda", tcps="0")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(CharacterError, match=r"rate\.usda: timeCodesPerSecond is 0; it must "
                           r"be a finite number > 0"):
            load_character(path)


# -- item 5 -------------------------------------------------------------------------------


@pytest.mark.parametrize("attribute, translations", [
    ("bind", [(0, 0, 0), (0, 3e38, 0), (0, 6e38, 0)]),  # world matrices
    ("rest", [(0, 0, 0), (0, 3e38, 0), (0, 3e38, 0)]),  # local: 6e38 once composed
])
def test_transforms_beyond_float32_are_refused(tmp_path, attribute, translations):
    path = _write(tmp_path, "huge.usda", **{attribute: _matrices(translations)})
    with pytest.raises(CharacterError, match=rf"huge\.usda: /Rig/Skel: {attribute}Transforms of "
                       r"joint 'root/mid/tip' .*beyond the float32 range"):
        load_character(path)
