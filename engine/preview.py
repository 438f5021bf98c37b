"""Material, world and light preview thumbnails (RenderEngine.is_preview).

Fast (tracer/progressive.py's preview_settings) and quiet: the preview scene's lights and
floor are Blender's, not the user's, so nothing there is worth a warning. The floor hides
itself from camera rays through its shader's alpha, which Lumina does not read: it is left
out (export/materials.py's hidden_from_camera_by_shader).
"""

from .export import ExportReport, export_scene
from .export.materials import hidden_from_camera_by_shader
from .final_render import trace_into_result
from .tracer.bands import BandRenderer
from .tracer.progressive import preview_settings


def render_preview(engine, depsgraph):
    """Render a preview thumbnail into `engine`'s RenderResult; its statistics, or None."""
    report = ExportReport()
    try:
        data = export_scene(depsgraph, report, skip=hidden_from_camera_by_shader)
        data.settings = preview_settings(data.settings)
        renderer = BandRenderer(data)
    except (ValueError, RuntimeError, MemoryError) as error:
        engine.report({"ERROR"}, f"Lumina: {error}")
        return None
    return trace_into_result(engine, depsgraph, renderer, report)
