"""GPU side: the moderngl context, textures and the ray caster."""

from .context import create_context
from .raycaster import Raycaster

__all__ = ["Raycaster", "create_context"]
