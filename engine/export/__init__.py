"""Blender depsgraph -> SceneData, one module per datablock.

scene.py walks the evaluated depsgraph and hands each object instance to the exporter of its
datablock: settings.py (scene.lumina, passes), camera.py (the scene camera and a viewport's),
lights.py, world.py, meshes.py (meshes, their instances and analytic spheres) and
materials.py (material node trees -> Blinn-Phong parameters). viewport_cache.py extends the
mesh export, through MeshCollector's public methods, with a cache that re-reads only what a
viewport's depsgraph updates changed.

These modules read Blender data only through the objects they are handed and import no bpy;
the maths they need is the tracer's (engine/tracer/).
"""

from .camera import export_camera, export_view_camera
from .report import ExportReport
from .scene import export_scene
from .settings import export_settings
from .viewport_cache import ExportCache

__all__ = ["ExportCache", "ExportReport", "export_camera", "export_scene", "export_settings",
           "export_view_camera"]
