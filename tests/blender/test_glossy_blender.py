"""scene.lumina.glossy_samples in real Blender (issue 18 item 2): the property, its export
into Settings, the Light Paths panel, and an F12 render of a rough metal ball whose glossy
rays follow k (docs/materials.md, "Glossy reflection and refraction")."""

from types import SimpleNamespace

import bpy
import numpy as np

from tests.support.cycles import fresh_scene, render_linear, scenes, stats


def export_settings(lumina):
    report = lumina.engine.export.ExportReport()
    return lumina.engine.export.export_scene(bpy.context.evaluated_depsgraph_get(),
                                             report).settings


class DrawLog:
    """Records the properties a panel draws, checking each is a real RNA property."""

    def __init__(self, log):
        self.log = log
        self.use_property_split = self.use_property_decorate = False
        self.active = True

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties, f"the panel draws unknown property {name!r}"
        self.log.append(name)

    def column(self, **kwargs):
        return DrawLog(self.log)

    row = box = column


def test_glossy_samples_defaults_to_4_is_exported_and_drawn_in_light_paths(lumina):
    scene = fresh_scene("LUMINA", 16, 12)
    prop = scene.lumina.bl_rna.properties["glossy_samples"]
    assert prop.default == 4 and prop.hard_min == 1
    scenes.add_camera((0.0, -5.0, 3.0), (0.0, 0.0, 0.0))
    assert export_settings(lumina).glossy_samples == 4
    scene.lumina.glossy_samples = 7
    assert export_settings(lumina).glossy_samples == 7
    assert lumina.engine.export.settings.SETTINGS_FIELDS["glossy_samples"] is int
    log = []
    lumina.ui.render_panels.LUMINA_PT_light_paths.draw(
        SimpleNamespace(layout=DrawLog(log)), SimpleNamespace(scene=scene))
    assert "glossy_samples" in log


def test_a_rough_metal_ball_renders_k_squared_glossy_rays_per_hit(tmp_path):
    counts = {}
    for k in (1, 3):
        scene = fresh_scene("LUMINA", 32, 24, world=(0.5, 0.5, 0.5))
        scenes.smooth_sphere("Ball", (0.0, 0.0, 0.0), 1.0,
                             scenes.metal_material("Rough", (0.9, 0.9, 0.9), 0.4), 32, 16)
        scenes.add_camera((0.0, -4.0, 0.0), (0.0, 0.0, 0.0), lens=50.0)
        scene.lumina.glossy_samples = k
        image = render_linear(scene, tmp_path / f"ball_{k}.exr", "LUMINA")
        assert np.isfinite(image).all()
        counts[k] = stats()["rays"]["glossy reflection"]
    assert 8.5 * counts[1] < counts[3] <= 9 * counts[1]
