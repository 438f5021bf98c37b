"""scene.lumina.glass_shadows in real Blender: the property, its export into Settings, the
Light Paths panel, the stats line's stage, and an F12 render of a glass slab over a floor
(docs/lights.md, "Light through glass")."""

import math
from types import SimpleNamespace

import bpy
import numpy as np
import pytest

from tests.support.cycles import (
    diffuse_bsdf_material,
    fresh_scene,
    plane,
    render_linear,
    scenes,
    stats,
)

ALBEDO, SUN = 0.8, 2.0
R0 = 0.04  # ((1.5 - 1) / (1.5 + 1))^2


def test_property_defaults_to_opaque_with_described_items():
    scene = fresh_scene("LUMINA", 16, 12)
    prop = scene.lumina.bl_rna.properties["glass_shadows"]
    assert prop.default == "OPAQUE" and scene.lumina.glass_shadows == "OPAQUE"
    items = {item.identifier: item.description for item in prop.enum_items}
    assert set(items) == {"OPAQUE", "FILTERED"}
    assert "blocks" in items["OPAQUE"] and "Fresnel" in items["FILTERED"]
    assert "Beer" in items["FILTERED"]


def export_settings(lumina):
    report = lumina.engine.export.ExportReport()
    return lumina.engine.export.export_scene(bpy.context.evaluated_depsgraph_get(),
                                             report).settings


def test_export_reads_glass_shadows_into_settings(lumina):
    fresh_scene("LUMINA", 16, 12)
    plane("Floor", 4.0, diffuse_bsdf_material("Floor", (0.5, 0.5, 0.5)))
    scenes.add_camera((0.0, -5.0, 3.0), (0.0, 0.0, 0.0))
    assert export_settings(lumina).glass_shadows == "OPAQUE"
    bpy.context.scene.lumina.glass_shadows = "FILTERED"
    assert export_settings(lumina).glass_shadows == "FILTERED"
    assert lumina.engine.export.settings.SETTINGS_FIELDS["glass_shadows"] is str


class FakeLayout:
    """Records (property, active) for each prop() a panel draws, checking the property is a
    real RNA property of what it is drawn from."""

    def __init__(self, log, active=True):
        self.log, self.active = log, active
        self.use_property_split = self.use_property_decorate = False

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties, f"the panel draws unknown property {name!r}"
        self.log.append((name, self.active))

    def column(self, **kwargs):
        return FakeLayout(self.log, self.active)

    row = box = column


def light_paths_drawn(lumina, scene):
    log = []
    lumina.ui.render_panels.LUMINA_PT_light_paths.draw(
        SimpleNamespace(layout=FakeLayout(log)), SimpleNamespace(scene=scene))
    return dict(log)


def test_light_paths_panel_draws_glass_shadows(lumina):
    scene = fresh_scene("LUMINA", 16, 12)
    assert lumina.ui.render_panels.LUMINA_PT_light_paths.is_registered
    drawn = light_paths_drawn(lumina, scene)
    assert drawn["glass_shadows"] is True
    assert list(drawn).index("glass_shadows") > list(drawn).index("fresnel")
    scene.lumina.shadows = False  # no shadow rays: greyed out
    assert light_paths_drawn(lumina, scene)["glass_shadows"] is False


def test_stage_is_named_only_when_it_ran(lumina):
    stages_that_ran = lumina.engine.final_render.stages_that_ran
    assert stages_that_ran({"camera": 4, "shadow": 4, "shadow through glass": 2}, 0) == \
        ["camera", "shading", "shadows", "shadows through glass"]
    assert stages_that_ran({"camera": 4, "shadow": 4, "shadow through glass": 0}, 0) == \
        ["camera", "shading", "shadows"]


def slab_over_floor():
    """A Principled glass slab (IOR 1.5, 0.3 thick, 10 wide) 1 above a Diffuse BSDF floor
    (albedo 0.8) under a sun of angle 0 at the zenith; an orthographic camera at z = 0.5
    looks straight down at the floor, below the slab, so camera rays cross no glass."""
    scene = fresh_scene("LUMINA", 24, 16)
    plane("Floor", 40.0, diffuse_bsdf_material("Floor", (ALBEDO,) * 3))
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 1.15))
    glass = bpy.context.active_object
    glass.name = "Slab"
    glass.scale = (10.0, 10.0, 0.3)
    glass.data.materials.append(scenes.glass_material("Slab Glass", 1.5))
    scenes.add_light("SUN", "Sun", (0.0, 0.0, 5.0), SUN)
    camera = scenes.add_camera((1.0, 0.5, 0.5), (1.0, 0.5, 0.0))
    camera.rotation_euler = (0.0, 0.0, 0.0)
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = 2.0
    return scene


@pytest.mark.parametrize("fresnel", ["SCHLICK", "EXACT"])
def test_glass_slab_lets_the_sun_through_when_filtered(tmp_path, fresnel):
    """F12 twice: OPAQUE leaves the floor under the slab black; FILTERED lights it with
    (1 - R)^2 = 0.9216 of the sun (kd / pi E (1 - R)^2), and the stats line names the
    stage."""
    scene = slab_over_floor()
    scene.lumina.fresnel = fresnel
    opaque = render_linear(scene, tmp_path / "opaque.exr", "LUMINA")[..., :3]
    opaque_stats = dict(stats())
    scene.lumina.glass_shadows = "FILTERED"
    filtered = render_linear(scene, tmp_path / "filtered.exr", "LUMINA")[..., :3]
    filtered_stats = dict(stats())
    expected = ALBEDO / math.pi * SUN * (1.0 - R0) ** 2
    print(f"\nslab, {fresnel}: OPAQUE max {opaque.max():.4g}, FILTERED mean "
          f"{filtered.mean():.6f}, expected {expected:.6f}; stages "
          f"{filtered_stats['stages']!r}")
    assert opaque.max() == 0.0
    assert (filtered > opaque + 0.4).all()
    np.testing.assert_allclose(filtered, expected, rtol=5e-3)
    assert "shadows through glass" in filtered_stats["stages"]
    assert filtered_stats["rays"]["shadow through glass"] > 0
    assert "shadows through glass" not in opaque_stats["stages"]
    assert "shadow through glass" not in opaque_stats["rays"]
