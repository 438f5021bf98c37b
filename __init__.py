"""Lumina: a Whitted ray-tracing render engine for Blender, through Embree.

bpy is imported inside register() so the tracer (engine/) stays importable and testable
without Blender.
"""


def register():
    import bpy

    from . import ui
    from .engine import render_engine

    ui.register()
    bpy.utils.register_class(render_engine.LuminaRenderEngine)


def unregister():
    import bpy

    from . import ui
    from .engine import render_engine
    from .engine.cluster import close_clients
    from .engine.tracer.workers import shutdown_pool

    bpy.utils.unregister_class(render_engine.LuminaRenderEngine)
    render_engine.free_viewports()
    ui.unregister()
    # The worker processes and the shared memory they map (atexit does it on Blender's exit).
    shutdown_pool()
    close_clients()
