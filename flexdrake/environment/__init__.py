"""The environment: meshes from scans (the ``paper`` mesher and Open3D's for comparison) and the
:class:`Environment` container of named parts (scan meshes, CAD objects, primitives)."""

from flexdrake.environment.config import PRESETS, MeshConfig
from flexdrake.environment.container import Environment, EnvPart
from flexdrake.environment.mesher import MESHERS, MeshResult, mesh_cloud

__all__ = [
    "MESHERS",
    "PRESETS",
    "EnvPart",
    "Environment",
    "MeshConfig",
    "MeshResult",
    "mesh_cloud",
]
