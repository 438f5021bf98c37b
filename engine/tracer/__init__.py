"""Lumina's tracer: pure numpy + embreex, importable without Blender.

scene.py (SceneData, the arrays export fills) -> accel.py and spheres.py (Embree BVH,
analytic spheres behind proxies) -> camera.py (camera rays) -> integrate.py (the wavefront
Whitted integrator: interaction.py, shading.py with lights.py, optics.py) -> film.py; bands.py
schedules bands and adaptive refinement (sampling.py), progressive.py the viewport's passes,
depth.py encodes the 8-bit depth map; geometry.py and vec.py are shared maths.

Nothing here imports bpy, gpu, mathutils, the rest of engine/ or ui/
(tests/pure/test_tracer_boundary.py enforces it).
"""
