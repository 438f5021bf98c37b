"""The checker-plane scene of the texture-filtering target (issue 14): a black-and-white
checker on a ground plane receding to the horizon, its hits with their ray cones, and the
RMSE of each way of looking the texture up against a 16 x 16 supersampled reference. Shared
by tests/pure/test_textures.py and scripts/bench_textures.py."""

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from engine.export.report import ExportReport
from engine.export.shader_graph import GraphCompiler
from engine.tracer.accel import Accelerator
from engine.tracer.attributes import validate_corner_attributes
from engine.tracer.camera import camera_cones, generate_camera_rays, region_pixel_centres
from engine.tracer.cones import cone_at_hits
from engine.tracer.interaction import surface_interaction
from engine.tracer.scene import Lights, Materials
from engine.tracer.shading import ShadingPlan
from engine.tracer.surface import material_rows_at_hits
from engine.tracer.textures import SRGB_TABLE, Texture, footprint_ellipse, uv_footprint
from engine.tracer.vec import dot
from tests.support.scenes_pure import MeshBuilder, perspective_camera, quad


def checker_texture(texels=512, check=8):
    """A black-and-white sRGB byte checker, `check` texels a square."""
    i = np.arange(texels) // check
    codes = ((i[:, None] + i[None, :]) % 2 * 255).astype(np.uint8)
    return Texture.from_texels(np.repeat(codes[:, :, None], 3, axis=2), SRGB_TABLE)


def ground_to_the_horizon(size=(64, 48), program=None, repeat=16.0):
    """A 1000 x 1000 ground quad seen from 1 above, looking a little down to the horizon;
    with a material `program`, its UV map "uv:" repeats every `repeat` units."""
    half = 500.0
    scene = MeshBuilder().add(quad([(-half, -half, 0), (half, -half, 0), (half, half, 0),
                                    (-half, half, 0)]), 0).scene(
        Materials.from_list([dict(name="ground", diffuse=(1.0, 1.0, 1.0), program=program)]),
        Lights.from_list([]),
        perspective_camera((0, 0, 1), (0, 10, 0.5), lens=35.0, size=size, clip=(0.1, 1e3)))
    if program is not None:
        uv = scene.vertices[scene.faces][:, :, :2] / repeat
        scene.corner_attributes = validate_corner_attributes({"uv:": uv}, len(scene.faces))
    return scene


def checker_program(texture):
    """diffuse = the texture at the UV map, compiled as the Image Texture node is
    (GraphCompiler.finish: what the export hands the tracer)."""
    compiler = GraphCompiler(SimpleNamespace(name="checker"), ExportReport())
    b = compiler.builder
    uv = b.emit("attribute", (), params=("uv:", 0, 3))[0]
    colour, _ = b.emit("image", (uv,), n_out=2, params=(
        b.texture(texture), "Linear", "REPEAT", "STRAIGHT", False))
    return compiler.finish({"diffuse": colour}, None)


@dataclass
class CheckerPlane:
    """The ground's camera hits: `rows` the pixels that hit, `si` their interactions with
    cone_width set, `uv` (2, N), the hit triangles' corners in UV and space (N, 3, k), as
    corner_attributes lays them out. The texture repeats every `repeat` units."""

    repeat: float = 16.0
    size: tuple = (64, 48)

    def __post_init__(self):
        self.texture = checker_texture()
        self.scene = ground_to_the_horizon(self.size, checker_program(self.texture),
                                           self.repeat)
        accel = Accelerator(self.scene)
        camera = self.scene.camera
        self.px, self.py = region_pixel_centres(0, 0, camera.width, camera.height)
        origins, directions, t_max, cos_axis = generate_camera_rays(camera, self.px, self.py)
        hits = accel.intersect(origins, directions, t_max)
        self.rows = np.flatnonzero(hits.hit)
        si = surface_interaction(self.scene, accel, hits, self.rows, origins, directions)
        cones = np.take(camera_cones(camera, cos_axis), self.rows, axis=1)
        cone_at_hits(self.scene, accel, cones, si)
        self.si = si
        world = np.take(accel.triangles.corners, si.prim, axis=1).reshape(3, 3, -1)
        self.world_corners = world.transpose(2, 0, 1)
        self.uv_corners = self.world_corners[:, :, :2] / self.repeat
        self.uv = si.p[:2].astype(np.float64) / self.repeat
        self.accel = accel

    def lod(self):
        """Isotropic ray-cone levels (uv_footprint, level_of_detail)."""
        footprint = uv_footprint(self.si.cone_width, dot(self.si.wo, self.si.ng),
                                 self.uv_corners, self.world_corners)
        return self.texture.level_of_detail(footprint)

    def ellipse(self):
        return footprint_ellipse(self.si.cone_width, -self.si.wo, self.si.ng,
                                 self.uv_corners, self.world_corners)

    def material_path(self):
        """Grey value per hit of the ground's material program, as shading reads it
        (surface.material_rows_at_hits with the hits' ray cones)."""
        rows = material_rows_at_hits(ShadingPlan(self.scene), self.scene, self.si)
        return rows[Materials.TABLE_ROWS["diffuse"]][0]

    def lookups(self):
        """Grey value per hit of each way of reading the texture."""
        texture = self.texture
        return {"bilinear, level 0": texture.sample(self.uv)[0][0],
                "ray cones, trilinear": texture.sample(self.uv, lod=self.lod())[0][0],
                "ray cones, anisotropic": texture.sample(self.uv,
                                                         footprint=self.ellipse())[0][0],
                "material program": self.material_path()}

    def reference(self, n=16):
        """The mean over n x n stratified points of each pixel of level-0 bilinear lookups
        (a 256-sample box-filtered render), and whether every point hit the ground."""
        camera = self.scene.camera
        total = np.zeros(len(self.px))
        everywhere = np.ones(len(self.px), bool)
        offsets = (np.arange(n) + 0.5) / n
        for oy in offsets:
            for ox in offsets:
                origins, directions, _, _ = generate_camera_rays(
                    camera, self.px - 0.5 + ox, self.py - 0.5 + oy)
                down = directions[2] < 0.0
                t = -origins[2] / np.where(down, directions[2], -1.0)
                points = origins + t * directions
                colour, _ = self.texture.sample(points[:2] / self.repeat)
                total += np.where(down, colour[0], 0.0)
                everywhere &= down
        return total[self.rows] / (n * n), everywhere[self.rows]

    def errors(self):
        """RMSE against the reference of each lookup, over pixels wholly on the ground."""
        reference, keep = self.reference()
        return {name: float(np.sqrt(np.mean((value[keep] - reference[keep]) ** 2)))
                for name, value in self.lookups().items()}
