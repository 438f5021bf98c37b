"""Volume Absorption of any density reaches the tracer as its coefficient, as Cycles reads it:
sigma = Density x (1 - Color) per unit (svm_node_closure_volume)."""

import bpy
import numpy as np
import pytest

from tests.support import scenes
from tests.support.cycles import ensure_lumina, fresh_scene


@pytest.mark.parametrize("density", [1.0, 1e3, 1e5])
def test_the_export_hands_on_the_coefficient(density):
    fresh_scene("LUMINA", 8, 8)
    scenes.add_camera((0.0, -4.0, 0.0), (0.0, 0.0, 0.0))
    colour = (0.5, 0.25, 0.9)
    glass = scenes.glass_material("Dense", absorption=colour, density=density)
    scenes.smooth_sphere("Ball", (0.0, 0.0, 0.0), 1.0, glass, 16, 8)
    addon = ensure_lumina()
    data = addon.engine.export.export_scene(bpy.context.evaluated_depsgraph_get())
    row = data.materials.names.index("Dense")
    expected = density * (1.0 - np.asarray(colour))
    np.testing.assert_allclose(data.materials.absorption[row], expected, rtol=1e-6)
