"""Shadow rays through glass (issue 15, item 4): Settings.glass_shadows 'FILTERED' against
closed forms and the float64 reference tracer, and 'OPAQUE' (the default) against the code
before the feature. Numbers measured are in docs/lights.md, "Light through glass".

The closed-form scenes: a white floor (z = 0) seen straight down by an orthographic camera
at z = 0.5, below every object it shades, so camera rays cross no glass and each pixel is
the floor's direct light kd / pi E cos(theta) T, with T what the glass above lets through
to the sun. Expected values come from formulas and tests/support/reference_tracer.py's
Fresnel functions, not from engine/.
"""

import dataclasses
import math

import numpy as np
import pytest

from engine.tracer import shading
from engine.tracer.bands import render_scene
from engine.tracer.scene import (
    LIGHT_SUN,
    VISIBLE_CAMERA,
    VISIBLE_SHADOW,
    Camera,
    Lights,
    Materials,
    Settings,
    Spheres,
)
from engine.tracer.shading import ShadingPlan, trace_shadow_rays
from engine.tracer.vec import dot
from tests.support.reference_tracer import (
    Tracer,
    compare,
    exact_reflectance,
    render_reference,
    schlick_reflectance,
)
from tests.support.scenes_pure import (
    GLASS,
    MATERIAL_SCENES,
    SCENES,
    MeshBuilder,
    box,
    ground,
    icosphere,
    look_at,
    point_light,
)

ALBEDO = 0.8
SUN = 2.0  # the sun's irradiance E
R0 = ((1.5 - 1.0) / (1.5 + 1.0)) ** 2  # 0.04
CLEAR = dict(name="clear glass", ior=1.5, **GLASS)
FLOOR = dict(name="floor", diffuse=(ALBEDO,) * 3)
WALKED = "shadow through glass"


def sun_at(degrees, half_angle=0.0):
    """A sun `degrees` from the zenith, in the xz plane, shining down towards +x."""
    theta = math.radians(degrees)
    return dict(kind=LIGHT_SUN, direction=(math.sin(theta), 0.0, -math.cos(theta)),
                intensity=(SUN, SUN, SUN), half_angle=half_angle)


def floor_camera(size=(8, 6), view=(1.0, 0.75), centre=(0.0, 0.0)):
    """Orthographic, at z = 0.5 looking straight down at the floor; image x is world x."""
    eye = (centre[0], centre[1], 0.5)
    return Camera(cam_to_world=look_at(eye, (centre[0], centre[1], 0.0), up=(0.0, 1.0, 0.0)),
                  width=size[0], height=size[1], plane_min=(-view[0] / 2, -view[1] / 2),
                  plane_max=(view[0] / 2, view[1] / 2), orthographic=True,
                  clip_start=0.1, clip_end=10.0)


def under_glass(materials, objects, lights=None, camera=None, spheres=(), visibility=None,
                **settings):
    """The floor (material 0) and `objects` ((mesh, material index) pairs) under `lights`
    (a sun at the zenith by default); FILTERED unless settings say otherwise."""
    mesh = MeshBuilder().add(ground(20.0), 0)
    face_object = [0, 0]
    for number, (shape, material) in enumerate(objects, start=1):
        mesh.add(shape, material)
        face_object += [number] * len(shape[1])
    settings = {"glass_shadows": "FILTERED", **settings}
    scene = mesh.scene(Materials.from_list([FLOOR, *materials]),
                       Lights.from_list(lights or [sun_at(0.0)]), camera or floor_camera(),
                       settings=Settings(**settings))
    return dataclasses.replace(scene, spheres=Spheres.from_list(list(spheres)),
                               face_object=np.array(face_object, np.int32),
                               object_visibility=visibility)


def slab(z, thickness, half=10.0):
    """A flat slab over the whole view, from z to z + thickness."""
    return box((0.0, 0.0, z + thickness / 2), (2 * half, 2 * half, thickness))


def lit_fraction(scene, cos_sun=1.0):
    """Each pixel's radiance over the unshadowed floor's kd / pi E cos: the T of its shadow
    ray; and the renderer."""
    renderer = render_scene(scene)
    rgb = renderer.film.rgba()[:, :3].astype(np.float64)
    return rgb / (ALBEDO / math.pi * SUN * cos_sun), renderer


def snell_cos(cos_i, n_i, n_t):
    return math.sqrt(1.0 - (n_i / n_t) ** 2 * (1.0 - cos_i * cos_i))


# --- 1. a clear slab at normal incidence -----------------------------------------------------

@pytest.mark.parametrize("half_angle", [0.0, math.radians(1.0)], ids=["hard sun", "soft sun"])
@pytest.mark.parametrize("fresnel", ["SCHLICK", "EXACT"])
def test_clear_slab_passes_two_fresnel_transmittances(fresnel, half_angle):
    """Sun at the zenith through a clear slab (IOR 1.5): T = (1 - R)^2 with R = 0.04, the
    product over the two interfaces (not the multiple-reflection sum (1 - R)^2 / (1 - R^2),
    0.16 % more); the same with the soft sun's 16 shadow rays of 1 degree. OPAQUE: black."""
    scene = under_glass([CLEAR], [(slab(1.0, 0.3), 1)],
                        lights=[sun_at(0.0, half_angle)], fresnel=fresnel)
    fraction, renderer = lit_fraction(scene)
    expected = (1.0 - R0) ** 2
    print(f"\nclear slab, {fresnel}, half angle {half_angle:.4f}: T {fraction.mean():.6f}, "
          f"(1 - R)^2 {expected:.6f}; rays {renderer.accel.stats.rays}")
    np.testing.assert_allclose(fraction, expected, rtol=5e-3)
    np.testing.assert_allclose(fraction, expected, rtol=1e-4 if half_angle else 2e-6)
    shadow_rays = renderer.accel.stats.rays["shadow"]
    # Each blocked ray is walked in, out, and once more to find the way to the sun clear.
    assert renderer.accel.stats.rays[WALKED] == 3 * shadow_rays
    scene.settings.glass_shadows = "OPAQUE"
    opaque, renderer = lit_fraction(scene)
    assert (opaque == 0.0).all() and WALKED not in renderer.accel.stats.rays


# --- 2. Beer's law inside a tinted slab ---------------------------------------------------------

TINT, TINT_DISTANCE = (0.5, 0.7, 0.9), 0.8


@pytest.mark.parametrize("thickness", [0.2, 0.6])
def test_tinted_slab_follows_beers_law(thickness):
    """T = (1 - R)^2 c^(d / D) per channel: absorption colour c left after D = 0.8 inside."""
    tinted = dict(CLEAR, absorption_color=TINT, absorption_distance=TINT_DISTANCE)
    fraction, _ = lit_fraction(under_glass([tinted], [(slab(1.0, thickness), 1)]))
    expected = (1.0 - R0) ** 2 * np.asarray(TINT) ** (thickness / TINT_DISTANCE)
    print(f"\ntinted slab d = {thickness}: T {fraction[0]}, expected {expected}")
    np.testing.assert_allclose(fraction, np.broadcast_to(expected, fraction.shape), rtol=1e-5)
    assert not np.allclose(expected, expected[0])  # a tint, not a grey


def test_beer_ratio_of_two_thicknesses():
    """T(0.6) / T(0.2) = c^(0.4 / D): the Fresnel factors cancel, what is left is Beer."""
    tinted = dict(CLEAR, absorption_color=TINT, absorption_distance=TINT_DISTANCE)
    thin, _ = lit_fraction(under_glass([tinted], [(slab(1.0, 0.2), 1)]))
    thick, _ = lit_fraction(under_glass([tinted], [(slab(1.0, 0.6), 1)]))
    np.testing.assert_allclose(thick / thin, np.broadcast_to(
        np.asarray(TINT) ** (0.4 / TINT_DISTANCE), thin.shape), rtol=1e-5)


# --- 3. opaque surfaces still block ------------------------------------------------------------

def test_opaque_box_blocks_fully():
    """A diffuse box over the floor, alone, under a glass slab or over one: no light."""
    grey = dict(name="grey", diffuse=(0.5, 0.5, 0.5))
    cases = {"box": [(box((0, 0, 1.5), (20, 20, 0.5)), 2)],
             "glass over box": [(slab(3.0, 0.3), 1), (box((0, 0, 1.5), (20, 20, 0.5)), 2)],
             "box over glass": [(slab(1.0, 0.3), 1), (box((0, 0, 2.5), (20, 20, 0.5)), 2)]}
    for name, objects in cases.items():
        fraction, renderer = lit_fraction(under_glass([CLEAR, grey], objects))
        print(f"\n{name}: max T {fraction.max()}, rays {renderer.accel.stats.rays}")
        assert (fraction == 0.0).all(), name


def test_a_box_that_casts_no_shadow_is_passed_by_the_walk_too():
    """An opaque box hidden from shadow rays (object visibility) over a glass slab: the walk
    through the glass sees what shadow rays see, so the slab's (1 - R)^2 comes through."""
    grey = dict(name="grey", diffuse=(0.5, 0.5, 0.5))
    visibility = np.array([3, 3, VISIBLE_CAMERA], np.uint8)  # floor, slab, hidden box
    scene = under_glass([CLEAR, grey], [(slab(1.0, 0.3), 1), (box((0, 0, 2.5), (20, 20, 0.5)),
                                                             2)], visibility=visibility)
    assert VISIBLE_SHADOW & visibility[2] == 0
    fraction, _ = lit_fraction(scene)
    np.testing.assert_allclose(fraction, (1.0 - R0) ** 2, rtol=2e-6)


# --- 4. at an angle: Schlick and exact Fresnel, unbent path, total internal reflection ----------

@pytest.mark.parametrize("fresnel", ["SCHLICK", "EXACT"])
def test_slab_at_an_angle_uses_the_chosen_fresnel_and_the_unbent_path(fresnel):
    """Sun 35 degrees from the normal through a tinted slab of thickness d: the unbent ray
    meets both faces at 35 degrees, each taken from the air side (Stokes' reciprocity), so
    T = (1 - R(35))^2 c^(d / (D cos 35)), the length it travels inside being d / cos 35 (not
    the refracted ray's d / cos theta_t). The exact equations give 0.6 % less T than
    Schlick here."""
    theta, d = math.radians(35.0), 0.3
    tinted = dict(CLEAR, absorption_color=TINT, absorption_distance=TINT_DISTANCE)
    scene = under_glass([tinted], [(slab(1.0, d), 1)], lights=[sun_at(35.0)], fresnel=fresnel)
    fraction, _ = lit_fraction(scene, math.cos(theta))
    c = math.cos(theta)
    expected = {}
    for name, equation in (("SCHLICK", schlick_reflectance), ("EXACT", exact_reflectance)):
        reflectance = equation(c, snell_cos(c, 1.0, 1.5), 1.0, 1.5)
        expected[name] = ((1 - reflectance) ** 2
                          * np.asarray(TINT) ** (d / (TINT_DISTANCE * c)))
    print(f"\n35 degrees, {fresnel}: T {fraction[0]}, Schlick {expected['SCHLICK']}, "
          f"exact {expected['EXACT']}")
    np.testing.assert_allclose(fraction, np.broadcast_to(expected[fresnel], fraction.shape),
                               rtol=1e-5)
    other = expected["EXACT" if fresnel == "SCHLICK" else "SCHLICK"]
    assert np.abs(fraction / other - 1.0).min() > 0.003  # told apart: 0.6 % here


@pytest.mark.parametrize("fresnel", ["SCHLICK", "EXACT"])
def test_past_the_critical_angle_a_slab_passes_what_real_glass_does(fresnel):
    """The unbent shadow ray meets the slab's far face from inside at the sun's own angle,
    past asin(1 / 1.5) = 41.81 degrees for a 60-degree sun; a real ray, refracted, meets it
    at the refracted angle and leaves. Each face's Fresnel term is taken from the air side
    (Stokes' reciprocity), so the slab passes (1 - R(60 degrees))^2, as real glass does,
    and no ray is totally reflected."""
    equation = exact_reflectance if fresnel == "EXACT" else schlick_reflectance
    for angle in (41.0, 42.5, 60.0, 80.0):
        cosine = math.cos(math.radians(angle))
        fraction, renderer = lit_fraction(under_glass(
            [CLEAR], [(slab(1.0, 0.3), 1)], lights=[sun_at(angle)], fresnel=fresnel), cosine)
        r = equation(cosine, snell_cos(cosine, 1.0, 1.5), 1.0, 1.5)
        print(f"\n{fresnel}: T at {angle} degrees {fraction.mean():.6f}, (1 - R)^2 "
              f"{(1 - r) ** 2:.6f}")
        np.testing.assert_allclose(fraction, (1 - r) ** 2, rtol=1e-5)
        # Three queries a ray: the slab's two faces, then the way to the light.
        assert renderer.accel.stats.rays[WALKED] == 3 * renderer.accel.stats.rays["shadow"]


# --- 5. two glass objects multiply --------------------------------------------------------------

def test_a_ray_through_two_glass_objects_multiplies_both():
    """A tinted IOR 1.5 slab and, above it, an IOR 2 slab of another tint: T is the product
    of both slabs' (1 - R)^2 c^(d / D)."""
    first = dict(CLEAR, name="first", absorption_color=(0.6, 0.8, 0.9), absorption_distance=0.5)
    second = dict(name="second", ior=2.0, absorption_color=(0.9, 0.5, 0.7),
                  absorption_distance=1.0, **GLASS)
    scene = under_glass([first, second], [(slab(1.0, 0.2), 1), (slab(2.0, 0.5), 2)])
    fraction, renderer = lit_fraction(scene)
    r2 = ((2.0 - 1.0) / (2.0 + 1.0)) ** 2
    expected = ((1 - R0) ** 2 * np.array([0.6, 0.8, 0.9]) ** (0.2 / 0.5)
                * (1 - r2) ** 2 * np.array([0.9, 0.5, 0.7]) ** (0.5 / 1.0))
    print(f"\ntwo slabs: T {fraction[0]}, expected {expected}")
    np.testing.assert_allclose(fraction, np.broadcast_to(expected, fraction.shape), rtol=1e-5)
    assert renderer.accel.stats.rays[WALKED] == 5 * renderer.accel.stats.rays["shadow"]


def test_sixteen_interfaces_pass_and_the_seventeenth_blocks():
    """Eight stacked clear slabs are 16 interfaces, the walk's bound (MAX_INTERFACES):
    (1 - R)^16 comes through; a ninth slab makes 18 and the ray counts as blocked."""
    stack = [(slab(1.0 + 0.5 * i, 0.1), 1) for i in range(9)]
    eight, _ = lit_fraction(under_glass([CLEAR], stack[:8]))
    np.testing.assert_allclose(eight, (1.0 - R0) ** 16, rtol=1e-5)
    nine, _ = lit_fraction(under_glass([CLEAR], stack))
    assert (nine == 0.0).all()


# --- 6. inside glass: the shadow ray's origin, the light -------------------------------------

def test_floor_inside_a_glass_tank_is_lit_through_its_lid():
    """The floor at the bottom of a tinted glass tank (a box z in [-0.5, 1.5] around it; the
    camera inside): the shadow ray starts inside the glass, so its first hit leaves it: T =
    (1 - R) c^(1.5 / D), Beer over the whole way up."""
    tinted = dict(CLEAR, absorption_color=TINT, absorption_distance=TINT_DISTANCE)
    fraction, _ = lit_fraction(under_glass([tinted], [(box((0, 0, 0.5), (8, 8, 2.0)), 1)]))
    expected = (1.0 - R0) * np.asarray(TINT) ** (1.5 / TINT_DISTANCE)
    np.testing.assert_allclose(fraction, np.broadcast_to(expected, fraction.shape), rtol=1e-5)


def test_light_inside_glass_is_absorbed_on_the_way_in():
    """A point light at z = 2 inside a tinted glass box z in [1, 3]; the floor point under
    it (one pixel, normal incidence): I / 4 x (1 - R) x c^(1 / D), Beer from the box's
    bottom face to the light."""
    tinted = dict(CLEAR, absorption_color=TINT, absorption_distance=TINT_DISTANCE)
    power = 100.0
    camera = floor_camera(size=(1, 1), view=(1e-3, 1e-3))
    scene = under_glass([tinted], [(box((0, 0, 2.0), (4, 4, 2.0)), 1)], camera=camera,
                        lights=[point_light((0.0, 0.0, 2.0), (1.0, 1.0, 1.0), power)])
    rgb = render_scene(scene).film.rgba()[0, :3]
    intensity = power / (4.0 * math.pi)
    expected = (ALBEDO / math.pi * intensity / 4.0 * (1.0 - R0)
                * np.asarray(TINT) ** (1.0 / TINT_DISTANCE))
    np.testing.assert_allclose(rgb, expected, rtol=1e-5)


# --- 7. a glass sphere's shadow ----------------------------------------------------------------

def sphere_shadow_scene(fresnel, sigma_colour=(0.7, 0.85, 0.95)):
    """An analytic glass sphere of radius 1 centred 2 above the floor, the sun at the zenith,
    the camera under it seeing 2.4 x 2.4 of floor at 48 x 48."""
    glass = dict(CLEAR, absorption_color=sigma_colour, absorption_distance=1.0)
    return under_glass([glass], [], camera=floor_camera((48, 48), (2.4, 2.4)),
                       spheres=[dict(centre=(0.0, 0.0, 2.0), radius=1.0, material=1)],
                       fresnel=fresnel)


def pixel_radii(size, view):
    """Distance of each pixel centre of floor_camera(size, view) from the axis, in the
    film's order (rows from the bottom)."""
    w, h = size
    x = (np.arange(w) + 0.5) / w * view[0] - view[0] / 2
    y = (np.arange(h) + 0.5) / h * view[1] - view[1] / 2
    return np.hypot(*np.meshgrid(x, y)).ravel()


@pytest.mark.parametrize("fresnel", ["SCHLICK", "EXACT"])
def test_glass_sphere_shadow_profile(fresnel):
    """Under the sphere, at distance rho from its axis, the unbent vertical ray crosses the
    sphere along a chord of length 2 cos(theta), sin(theta) = rho, meeting both faces at
    theta: T = (1 - R(theta))^2 c^(2 cos theta), each face from the air side, out to the
    rim (no total internal reflection: no black ring); outside, full sun. Pixels within
    0.03 of the rim are left out (a pixel there is part one, part the other)."""
    colour = np.array([0.7, 0.85, 0.95])
    fraction, renderer = lit_fraction(sphere_shadow_scene(fresnel, tuple(colour)))
    rho = pixel_radii((48, 48), (2.4, 2.4))
    equation = exact_reflectance if fresnel == "EXACT" else schlick_reflectance
    expected = np.ones((len(rho), 3))
    for k, r in enumerate(rho):
        if r >= 1.0:
            continue
        c = math.sqrt(1.0 - r * r)
        reflectance = equation(c, snell_cos(c, 1.0, 1.5), 1.0, 1.5)
        expected[k] = (1 - reflectance) ** 2 * colour ** (2.0 * c)
    clear = np.abs(rho - 1.0) > 0.03
    inside, rim = clear & (rho < 1.0), clear & (rho > 1.0 / 1.5) & (rho < 1.0)
    print(f"\nsphere shadow, {fresnel}: centre T {fraction[np.argmin(rho)]}, "
          f"{int(inside.sum())} pixels inside; max error "
          f"{np.abs(fraction - expected)[clear].max():.2e}")
    assert inside.sum() > 900 and rim.sum() > 300
    # Near the rim the Fresnel term is steep in the float32 hit point: 2e-5 there.
    np.testing.assert_allclose(fraction[clear], expected[clear], rtol=1e-5, atol=3e-5)
    assert (fraction[rim] > 0.0).all()  # lit out to the rim, as a real glass ball's is


def test_mesh_glass_sphere_shadow_matches_the_reference():
    """A faceted glass icosphere (320 triangles) over the floor: Lumina's filtered shadow
    against the float64 reference's, pixel by pixel (the facets' normals decide the
    Fresnel factors in both)."""
    glass = dict(CLEAR, absorption_color=(0.7, 0.85, 0.95), absorption_distance=1.0)
    sphere = icosphere((0.0, 0.0, 2.0), 1.0, 2)
    scene = under_glass([glass], [(sphere[:2], 1)], camera=floor_camera((48, 48), (2.4, 2.4)),
                        fresnel="EXACT")
    lumina = render_scene(scene).film.rgba()
    reference = render_reference(scene, Tracer(scene))
    steps = compare(lumina, reference)
    fraction = lumina[:, :3] / (ALBEDO / math.pi * SUN)
    rho = pixel_radii((48, 48), (2.4, 2.4))
    print(f"\nicosphere shadow: {np.mean(steps <= 1.0):.4%} within 1/255, max "
          f"{steps.max():.3f}/255; centre T {fraction[np.argmin(rho)]}")
    assert np.mean(steps <= 1.0) >= 0.995 and steps.max() <= 4.0
    assert (fraction[rho < 0.4, 2] > 0.7).all()  # lit through the middle (blue: 0.95)
    assert (fraction[(rho > 0.78) & (rho < 0.9)] > 0.0).all()  # no black ring


# --- 8. the material scenes against the float64 reference --------------------------------------

@pytest.mark.parametrize("name", ["glass_sphere", "glass_sphere_from_above", "glass_slab"])
def test_filtered_shadows_match_the_reference(name):
    """tests/pure/test_materials.py's glass scenes with FILTERED shadows: Lumina against
    the reference's independent walk (float64, brute force, winding normals), and both
    far from the OPAQUE image where glass shades the ground."""
    scene = MATERIAL_SCENES[name]()
    scene.settings.glass_shadows = "FILTERED"
    lumina = render_scene(scene).film.rgba()
    reference = render_reference(scene, Tracer(scene))
    steps = compare(lumina, reference)
    opaque = render_scene(MATERIAL_SCENES[name]()).film.rgba()
    lifted = compare(lumina, opaque)
    print(f"\n{name}: {np.mean(steps <= 1.0):.4%} within 1/255 of the reference, max "
          f"{steps.max():.3f}/255; {int((lifted > 10).sum())} pixels lighter than OPAQUE "
          f"by more than 10/255, max {lifted.max():.1f}/255")
    assert np.mean(steps <= 1.0) >= 0.995 and steps.max() <= 4.0
    assert (lifted > 10).sum() >= 20


# --- 9. OPAQUE: the default, bit-identical to the code before ----------------------------------

def add_before_glass_shadows(self, origins, colour, to_light, dist, scale, aim=None):
    """LightAccumulator.add as it was before glass shadows (commit ced1cad), verbatim but
    for the shadow rays' aim (the spheres' aimed cull, added later), passed through."""
    si = self.si
    lit = (dot(si.ns, to_light) > 0.0) & (scale > 0.0)
    if origins is not None:
        lit = trace_shadow_rays(self.accel, origins, to_light, dist, lit, aim)
    weight = np.maximum(dot(si.ns, to_light), np.float32(0.0)) * scale * lit
    self.diffuse += colour * weight
    if self.specular is not None:
        self.specular += colour * (weight * shading.specular_where_lit(self.mat, si, to_light,
                                                                       weight))


ALL_SCENES = {**SCENES, **MATERIAL_SCENES}


@pytest.mark.parametrize("name", list(ALL_SCENES))
def test_opaque_renders_as_before(name, monkeypatch):
    """Settings without glass_shadows, 'OPAQUE' said explicitly, and the light accumulator
    of the code before the feature give the same bits, and no ray is walked through glass;
    'FILTERED' in a scene without glass is 'OPAQUE'."""
    default = render_scene(ALL_SCENES[name]())
    assert default.scene.settings.glass_shadows == "OPAQUE"
    assert default.plan.glass is None
    explicit = ALL_SCENES[name]()
    explicit.settings.glass_shadows = "OPAQUE"
    explicit = render_scene(explicit)
    with monkeypatch.context() as patch:
        patch.setattr(shading.LightAccumulator, "add", add_before_glass_shadows)
        before = render_scene(ALL_SCENES[name]())
    for other in (explicit, before):
        np.testing.assert_array_equal(other.film.rgba(), default.film.rgba())
        assert other.accel.stats.rays == default.accel.stats.rays
    assert WALKED not in default.accel.stats.rays
    has_glass = bool((default.scene.materials.transmission > 0.5).any())
    filtered = ALL_SCENES[name]()
    filtered.settings.glass_shadows = "FILTERED"
    assert (ShadingPlan(filtered).glass is not None) == has_glass
    if not has_glass:
        np.testing.assert_array_equal(render_scene(filtered).film.rgba(),
                                      default.film.rgba())


@pytest.mark.parametrize("name", ["glass_sphere", "glass_slab", "prism_and_mirror"])
def test_filtered_only_adds_light(name):
    """One ray per pixel (no adaptive refinement, which would pick other pixels): shadow rays
    nothing blocks keep the same bits (their light is multiplied by exactly 1), glass only
    lets more through, so FILTERED is at least OPAQUE in every pixel and channel."""
    opaque = render_scene(MATERIAL_SCENES[name]()).film.rgba()
    scene = MATERIAL_SCENES[name]()
    scene.settings.glass_shadows = "FILTERED"
    filtered = render_scene(scene).film.rgba()
    assert scene.settings.antialiasing == "NONE"
    assert (filtered >= opaque).all()
    assert np.isfinite(filtered).all()


def test_walk_stops_below_the_throughput_cutoff():
    """A slab that passes 1e-3 of the light (c^(d / D) with c = 0.01): with the default
    cutoff 1/512 the ray stops inside and passes nothing; with cutoff 0 the 1e-3 arrives."""
    dark = dict(CLEAR, absorption_color=(0.01, 0.01, 0.01), absorption_distance=0.3)
    scene = under_glass([dark], [(slab(1.0, 0.45), 1)])
    fraction, _ = lit_fraction(scene)
    assert (fraction == 0.0).all()
    scene.settings.min_throughput = 0.0
    fraction, _ = lit_fraction(scene)
    np.testing.assert_allclose(fraction, (1 - R0) ** 2 * 0.01 ** 1.5, rtol=1e-4)
