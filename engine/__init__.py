"""Lumina's tracer: pure numpy + embreex, importable without bpy (except render_engine and
export, which talk to Blender)."""
