"""USD output: point caches, UsdSkel rigs, helper prims, validation. The only place importing pxr.

Main entry point: :func:`bake_scene`. Writers for custom pipelines: :class:`PointCacheWriter`,
:class:`SphereHelperWriter`, :class:`BoneCurvesWriter`, ``warpskin.usd.skel.SkelRigWriter``.
"""

from .bake import FORMATS, BakeResult, bake_scene, baked_points, choose_format
from .helpers import BoneCurvesWriter, SphereHelperWriter, bone_curve_points
from .points import PointCacheWriter, points_extent
from .skel import SKINNING_METHOD_TOKENS, SkelRigWriter, rig_parts
from .stage import USD_EXTENSIONS, check_usd_path, create_stage, gf_matrix, gf_matrix_array
from .validate import ValidationIssue, validate_file, validate_stage

__all__ = [
    "FORMATS",
    "SKINNING_METHOD_TOKENS",
    "USD_EXTENSIONS",
    "BakeResult",
    "BoneCurvesWriter",
    "PointCacheWriter",
    "SkelRigWriter",
    "SphereHelperWriter",
    "ValidationIssue",
    "bake_scene",
    "baked_points",
    "bone_curve_points",
    "check_usd_path",
    "choose_format",
    "create_stage",
    "gf_matrix",
    "gf_matrix_array",
    "points_extent",
    "rig_parts",
    "validate_file",
    "validate_stage",
]
