"""Lumina's engine. tracer/ is the pure numpy + embreex tracer; export/ turns Blender's
depsgraph into its SceneData; the modules here are the Blender side: the RenderEngine
(render_engine.py) dispatching to the final render, previews and the viewport, the drawing
of the viewport's image and colour management."""
