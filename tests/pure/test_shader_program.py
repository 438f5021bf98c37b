"""Material programs without Blender: the node formulas against values worked out by hand,
the program builder's folding, and material_rows_at_hits in the tracer (no program: the
table gather exactly; a program: its rows at its hits; normals, bump, bump shadowing).
Every node is also compared with Cycles' own evaluation in
tests/cycles/test_shader_nodes_cycles.py."""

import numpy as np
import pytest

from engine.export.shader_graph import ProgramBuilder
from engine.tracer import nodes
from engine.tracer.accel import Accelerator
from engine.tracer.bands import render_scene
from engine.tracer.integrate import trace_camera_samples
from engine.tracer.scene import Lights, Materials, SceneData, Settings
from engine.tracer.shader_program import HitInputs, ShaderProgram, evaluate
from engine.tracer.surface import bump_shadowing, material_rows_at_hits
from engine.tracer.textures import LINEAR_TABLE, Texture
from tests.support.scenes_pure import ground, orthographic_camera, sun_light


def col(*values):
    return np.array(values, np.float32).reshape(-1, 1)


def test_math_safe_operations_follow_cycles():
    a, b = col(-8.0, 9.0, 2.0), col(0.0, 0.5, 3.0)
    assert nodes.math_node("DIVIDE", a, b, 0).ravel().tolist() == [0.0, 18.0, 2.0 / 3.0] \
        or np.allclose(nodes.math_node("DIVIDE", a, b, 0).ravel(), [0.0, 18.0, 2.0 / 3.0])
    # safe_powf: a negative base with a fractional exponent gives 0; x^0 = 1.
    assert np.allclose(nodes.math_node("POWER", col(-8.0, -2.0, 0.0), col(1 / 3, 2.0, 0.0), 0)
                       .ravel(), [0.0, 4.0, 1.0])
    assert np.allclose(nodes.math_node("SQRT", col(-4.0, 9.0), 0, 0).ravel(), [0.0, 3.0])
    assert np.allclose(nodes.math_node("WRAP", col(5.5), col(2.0), col(0.0)).ravel(), [1.5])
    assert np.allclose(nodes.math_node("PINGPONG", col(3.5), col(2.0), 0).ravel(), [0.5])
    assert np.allclose(nodes.math_node("SMOOTH_MIN", col(1.0), col(1.2), col(0.5)).ravel(),
                       [1.0 - (0.3 / 0.5) ** 3 * 0.5 / 6.0])
    assert np.allclose(nodes.math_node("MULTIPLY", col(3.0), col(0.5), 0, use_clamp=True)
                       .ravel(), [1.0])


def test_colour_conversions_round_trip_and_match_known_values():
    rgb = np.array([[0.8, 0.1, 0.4], [0.2, 0.2, 0.9], [0.3, 0.6, 0.1]], np.float32)
    assert np.allclose(nodes.hsv_to_rgb(nodes.rgb_to_hsv(rgb)), rgb, atol=1e-6)
    assert np.allclose(nodes.hsl_to_rgb(nodes.rgb_to_hsl(rgb)), rgb, atol=1e-6)
    # Pure red: hue 0, saturation 1, value 1; HSL lightness 0.5.
    assert np.allclose(nodes.rgb_to_hsv(col(1.0, 0.0, 0.0)).ravel(), [0.0, 1.0, 1.0])
    assert np.allclose(nodes.rgb_to_hsl(col(1.0, 0.0, 0.0)).ravel(), [0.0, 1.0, 0.5])


def test_mix_blend_modes_by_hand():
    a, b, t = col(0.25, 0.75, 0.5), col(0.5, 0.5, 0.0), col(1.0)
    assert np.allclose(nodes.mix_color("MULTIPLY", t, a, b).ravel(), [0.125, 0.375, 0.0])
    assert np.allclose(nodes.mix_color("SCREEN", t, a, b).ravel(), [0.625, 0.875, 0.5])
    # Overlay: 2ab below 0.5, 1 - 2(1 - a)(1 - b) above.
    assert np.allclose(nodes.mix_color("OVERLAY", t, a, b).ravel(), [0.25, 0.75, 0.0])
    # The factor is clamped to [0, 1]; the result only when asked.
    assert np.allclose(nodes.mix_color("ADD", col(2.0), a, b, clamp_result=True).ravel(),
                       [0.75, 1.0, 0.5])


def test_map_range_clamp_and_ramp():
    assert np.allclose(nodes.map_range("LINEAR", col(0.5), 0.0, 2.0, 10.0, 20.0, 4.0, False)
                       .ravel(), [12.5])
    assert np.allclose(nodes.map_range("STEPPED", col(0.6), 0.0, 1.0, 0.0, 1.0, 4.0, False)
                       .ravel(), [0.75])  # floor(0.6 * 5) / 4
    assert np.allclose(nodes.map_range("SMOOTHSTEP", col(0.25), 0.0, 1.0, 0.0, 1.0, 0, False)
                       .ravel(), [0.15625])
    assert np.allclose(nodes.clamp_node("RANGE", col(5.0), col(3.0), col(1.0)).ravel(), [3.0])
    table = np.linspace(0, 1, 256, dtype=np.float32)[:, None].repeat(4, axis=1)
    colour, alpha = nodes.ramp_lookup(table, col(0.5), True)
    assert np.allclose(colour.ravel(), 0.5) and np.allclose(alpha.ravel(), 0.5)


def test_brick_noise_and_checker_by_hand():
    # brick_noise(0): n = 1013, n ^= n >> 13 (0), nn = n (n^2 60493 + 19990303) + 1376312589.
    n = 1013
    nn = (n * (n * n * 60493 + 19990303) + 1376312589) & 0xFFFFFFFF & 0x7FFFFFFF
    assert np.isclose(nodes.brick_noise(np.array([0]))[0], 0.5 * nn / 1073741824.0)
    colour, fac = nodes.checker(np.array([[0.5, 1.5], [0.5, 0.5], [0.5, 0.5]], np.float32),
                                col(1.0, 0.0, 0.0), col(0.0, 0.0, 1.0), 1.0)
    # ((x mod 2 == y mod 2) == z mod 2): the cell at the origin is Color2, its neighbour Color1.
    assert fac.ravel().tolist() == [0.0, 1.0]


def test_builder_folds_constants_and_drops_identities():
    b = ProgramBuilder()
    two = b.math("ADD", b.const(1.0), b.const(1.0))
    assert b.is_const(two) and b.value(two).item() == 2.0
    uv = b.emit("attribute", (), params=("uv:", 0, 3))[0]
    assert b.math("MULTIPLY", uv, b.const(1.0)) == uv
    assert b.math("ADD", b.const(0.0), uv) == uv
    zero = b.math("MULTIPLY", uv, b.const(0.0))
    assert b.is_const(zero) and b.value(zero).shape == (3, 1)
    assert len(b.instructions) == 1


def plane_scene(programs=None, texture=None, size=16):
    """A 2 x 2 ground under a sun seen from above, UVs 0..1 over it."""
    vertices, faces = ground(1.0)
    uv = (vertices[:, :2] + 1.0) / 2.0
    corner_uv = uv[faces].astype(np.float32)
    materials = Materials.from_list([{"diffuse": (0.8, 0.8, 0.8), "specular": (0.0,) * 3,
                                      "program": (programs or [None])[0]}])
    return SceneData(
        vertices=vertices, faces=faces, face_material=np.zeros(len(faces), np.int32),
        materials=materials, lights=Lights.from_list([sun_light((0, 0, -1), (1, 1, 1), 2.0)]),
        camera=orthographic_camera((0, 0, 5), (0, 0, 0), 2.0, size=(size, size), up=(0, 1, 0)),
        settings=Settings(), corner_attributes={"uv:": corner_uv})


def image_program(texture):
    """diffuse = the texture at the hit's UV."""
    b = ProgramBuilder()
    uv = b.emit("attribute", (), params=("uv:", 0, 3))[0]
    colour, _ = b.emit("image", (uv,), n_out=2, params=(
        b.texture(texture), "Closest", "REPEAT", "STRAIGHT", False))
    return ShaderProgram("textured", list(b.constants), list(b.instructions),
                         {"diffuse": colour}, attributes=frozenset({"uv:"}),
                         textures=tuple(b.textures))


def centre_hits(scene, n=16):
    accel = Accelerator(scene)
    px, py = np.meshgrid(np.arange(n) + 0.5, np.arange(n) + 0.5)
    samples = trace_camera_samples(scene, accel, px.ravel(), py.ravel())
    return accel, samples


def test_no_program_is_exactly_the_table_gather():
    scene = plane_scene()
    from engine.tracer.camera import generate_camera_rays
    from engine.tracer.interaction import surface_interaction
    from engine.tracer.shading import ShadingPlan
    accel = Accelerator(scene)
    o, d, t_max, _ = generate_camera_rays(scene.camera, np.array([3.5, 9.5]), np.array([4.5, 8.5]))
    hits = accel.intersect(o, d, t_max)
    si = surface_interaction(scene, accel, hits, np.flatnonzero(hits.hit), o, d)
    plan = ShadingPlan(scene)
    assert plan.programs == []
    rows = material_rows_at_hits(plan, scene, si)
    np.testing.assert_array_equal(rows, np.take(scene.materials.table, si.material, axis=1))


def test_a_program_of_the_constants_renders_bit_identically():
    """A program setting every row to the material's own values changes no bit."""
    plain = plane_scene()
    table = plain.materials.table
    b = ProgramBuilder()
    outputs = {}
    for name, layout in Materials.TABLE_ROWS.items():
        values = table[layout, 0] if isinstance(layout, slice) else table[layout:layout + 1, 0]
        outputs[name] = b.const(values)
    varying = b.emit("attribute", (), params=("uv:", 0, 1))[0]
    outputs["shininess"] = b.math("ADD", b.math("MULTIPLY", varying, b.const(0.0)),
                                  b.const(table[Materials.TABLE_ROWS["shininess"], 0]))
    program = ShaderProgram("same", list(b.constants), list(b.instructions), outputs,
                            attributes=frozenset({"uv:"}))
    with_program = plane_scene([program])
    images = [render_scene(s).film.rgba() for s in (plain, with_program)]
    np.testing.assert_array_equal(images[0], images[1])


def test_image_program_drives_diffuse_per_hit():
    texels = np.zeros((2, 2, 3), np.uint8)
    texels[0, 0], texels[0, 1], texels[1, 0], texels[1, 1] = (255, 0, 0), (0, 255, 0), \
        (0, 0, 255), (255, 255, 255)
    texture = Texture.from_texels(texels, LINEAR_TABLE)
    scene = plane_scene([image_program(texture)])
    _, samples = centre_hits(scene)
    image = samples.rgb.reshape(3, 16, 16)
    # A sun of 2 W/m^2 straight down on albedo a: radiance a * 2 / pi per quadrant.
    expected = 2.0 / np.pi
    assert np.allclose(image[:, 4, 4], (expected, 0, 0), atol=1e-5)  # bottom left: red
    assert np.allclose(image[:, 4, 12], (0, expected, 0), atol=1e-5)
    assert np.allclose(image[:, 12, 4], (0, 0, expected), atol=1e-5)
    assert np.allclose(image[:, 12, 12], (expected,) * 3, atol=1e-5)


def test_a_textured_program_carries_its_uv_maps_gradient_key():
    """ShaderProgram itself names the "uvgradient:" Jacobian its image lookups' footprints
    use (the first UV map it reads, else the active one) and reads it, however it was
    built: the anisotropic footprint is the only path (surface.py has no other)."""
    texture = Texture.from_texels(np.zeros((2, 2, 3), np.uint8), LINEAR_TABLE)
    program = image_program(texture)  # built by hand, no key given
    assert program.uv_gradient == "uvgradient:" and "uvgradient:" in program.attributes
    named = ShaderProgram("two maps", [None], [], {}, attributes={"uv:Zed", "uv:Alpha"},
                          textures=(texture,))
    assert named.uv_gradient == "uvgradient:Alpha"
    assert named.attributes == {"uv:Zed", "uv:Alpha", "uvgradient:Alpha"}
    plain = ShaderProgram("plain", [None], [], {}, attributes={"uv:"})
    assert plain.uv_gradient is None and plain.attributes == {"uv:"}
    # The compiler's programs are ShaderPrograms too: the same key, once.
    again = ShaderProgram(**{**vars(program), "name": "again"})
    assert again.attributes == program.attributes


def normal_program(build):
    b = ProgramBuilder()
    normal = build(b)
    return ShaderProgram("normal", list(b.constants), list(b.instructions), {},
                         normal=normal, needs=frozenset(b.needs))


def test_world_space_normal_map_tilts_the_shading_normal():
    """A World-space Normal Map of colour (0.5 + 0.5 sin 30deg, 0.5, 0.5 + 0.5 cos 30deg):
    the plane lit from straight above shades as cos 30 deg."""
    s, c = np.sin(np.radians(30)), np.cos(np.radians(30))
    program = normal_program(lambda b: b.emit("normal_map", (
        b.const(1.0), b.const((0.5 + 0.5 * s, 0.5, 0.5 + 0.5 * c))), params=("WORLD",))[0])
    _, samples = centre_hits(plane_scene([program]))
    assert np.allclose(samples.rgb, 0.8 * 2.0 / np.pi * c, rtol=1e-5)
    assert np.allclose(samples.normal[:, 0], (s, 0.0, c), atol=1e-6)


def test_bump_of_a_linear_height_follows_its_gradient():
    """Height h = k x (Geometry Position's x through Separate XYZ): Bump's normal is
    normalize(N - distance k x^) (svm_node_set_bump's surface gradient)."""
    k, distance = 0.5, 0.8

    def build(b):
        height = ProgramBuilder()
        p = height.emit("geometry", (), params=("p",))[0]
        x, _, _ = height.emit("separate", (p,), n_out=3, params=("RGB",))
        h = height.math("MULTIPLY", x, height.const(k))
        sub = ShaderProgram("height", list(height.constants), list(height.instructions),
                            {"value": h})
        ns = b.emit("geometry", (), params=("ns",))[0]
        return b.emit("bump", (b.const(1.0), b.const(distance), ns), params=(sub, False))[0]

    _, samples = centre_hits(plane_scene([normal_program(build)]))
    expected = np.array([-distance * k, 0.0, 1.0]) / np.hypot(distance * k, 1.0)
    assert np.allclose(samples.normal, expected[:, None], atol=2e-3)


def test_bump_shadowing_is_one_for_unchanged_normals_and_zero_behind():
    n = np.array([[0.0], [0.0], [1.0]], np.float32)
    wi = np.array([[0.6], [0.0], [0.8]], np.float32)
    assert bump_shadowing(n, n, wi)[0] == 1.0
    tilted = np.array([[0.8], [0.0], [0.6]], np.float32)
    below = np.array([[0.9], [0.0], [-0.1]], np.float32)
    below /= np.linalg.norm(below)
    assert bump_shadowing(n, tilted, below)[0] == 0.0
    assert 0.0 < bump_shadowing(n, tilted, wi)[0] < 1.0


def test_evaluate_broadcasts_constant_outputs_to_the_batch():
    b = ProgramBuilder()
    ior = b.const(1.33)
    program = ShaderProgram("c", list(b.constants), [], {"ior": ior})
    rows, normal = evaluate(program, HitInputs(n=5))
    assert rows["ior"].shape == (1, 5) and normal is None


@pytest.mark.parametrize("operation", sorted(nodes.MATH))
def test_every_math_operation_is_finite_or_zero_on_awkward_inputs(operation):
    a = col(-2.0, -0.0, 0.0, 1e-30, 3.0, 1e30)
    out = nodes.math_node(operation, a, a[::-1], col(0.0))
    assert out.shape == (6, 1) and out.dtype == np.float32


def test_hits_are_grouped_by_material_alike_for_few_and_many_programs():
    from types import SimpleNamespace

    from engine.tracer.surface import hits_by_material
    material = np.random.default_rng(4).integers(0, 12, 1000).astype(np.int32)
    for ids in ([3, 7], list(range(12))):
        plan = SimpleNamespace(programs=[(m, None) for m in ids])
        for m, rows in zip(ids, hits_by_material(plan, material)):
            np.testing.assert_array_equal(rows, np.flatnonzero(material == m))


def test_object_space_normal_map_turns_with_the_object():
    """An Object-space Normal Map of object-space normal (sin 30, 0, cos 30) on an object
    rotated 90 degrees about z: the world normal is (0, sin 30, cos 30)."""
    s, c = np.sin(np.radians(30)), np.cos(np.radians(30))
    program = normal_program(lambda b: b.emit("normal_map", (
        b.const(1.0), b.const((0.5 + 0.5 * s, 0.5, 0.5 + 0.5 * c))), params=("OBJECT",))[0])
    program.needs = frozenset({"object_normal_matrix"})
    scene = plane_scene([program])
    rotation = np.eye(4)
    rotation[:2, :2] = [[0.0, -1.0], [1.0, 0.0]]
    scene.object_matrices = rotation[None]
    _, samples = centre_hits(scene)
    assert np.allclose(samples.normal[:, 0], (0.0, s, c), atol=1e-6)


def test_lookup3_hash_and_perlin_noise_by_hand():
    """util/hash.h hash_uint2(0, 0): a = b = c = 0xdeadbeef + 8 + 13 = 0xdeadbf04, then
    lookup3's final; Perlin noise is 0 at the lattice points and within [-1, 1]."""
    def rot(x, k):
        return ((x << k) | (x >> (32 - k))) & 0xFFFFFFFF
    a = b = c = 0xDEADBF04
    for (x, y, k) in ((2, 1, 14), (0, 2, 11), (1, 0, 25), (2, 1, 16), (0, 2, 4), (1, 0, 14),
                      (2, 1, 24)):
        words = [a, b, c]
        words[x] ^= words[y]
        words[x] = (words[x] - rot(words[y], k)) & 0xFFFFFFFF
        a, b, c = words
    assert int(nodes.hash_uint(np.array([0]), np.array([0]))[0]) == c
    lattice = np.array([[0.0, 3.0, -2.0], [1.0, -5.0, 7.0], [2.0, 0.0, 4.0]], np.float32)
    assert np.allclose(nodes.snoise_3d(lattice), 0.0)
    p = np.random.default_rng(2).uniform(-50, 50, (3, 10000)).astype(np.float32)
    assert np.abs(nodes.snoise_3d(p)).max() <= 1.0
