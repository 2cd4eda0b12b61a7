"""Secondary motion: VRM spring bones and soft-tissue jiggle, stepped on a Warp device.

* :mod:`.springs` — host descriptions (:class:`SpringChain`, :class:`Collider`,
  :class:`ColliderGroup`, :class:`SpringSet`);
* :mod:`.model` — :class:`SpringModel` (static, built once), :class:`SpringState`,
  :meth:`SpringModel.step` (``state_in → state_out``);
* :mod:`.simulate` — a clip driving the chain roots: :func:`simulate_animation`;
* :mod:`.character` — a character's springs over one of its clips: :func:`simulate_clip`;
* :mod:`.combine` — several characters in one model: :func:`simulate_animations`;
* :mod:`.jiggle` — :class:`Jiggle`, a deformer of damped vertex springs; :func:`add_jiggle`
  (weights painted in a vertex attribute).

See docs/DYNAMICS.md.
"""

from .character import simulate_clip
from .combine import simulate_animations
from .jiggle import Jiggle, add_jiggle, joint_falloff
from .model import SpringModel, SpringState
from .simulate import SpringSimulator, simulate_animation
from .springs import Collider, ColliderGroup, SpringChain, SpringError, SpringSet

__all__ = [
    "Collider",
    "ColliderGroup",
    "Jiggle",
    "SpringChain",
    "SpringError",
    "SpringModel",
    "SpringSet",
    "SpringSimulator",
    "SpringState",
    "add_jiggle",
    "joint_falloff",
    "simulate_animation",
    "simulate_animations",
    "simulate_clip",
]
