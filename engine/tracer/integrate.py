"""The wavefront Whitted integrator.

Camera rays -> hits -> direct light with shadow rays -> mirror, reflection and refraction
rays with their weights -> the next batch, until `max_depth` or until no ray's weight can
change an 8-bit pixel. All rays of a batch live in structure-of-arrays numpy arrays; Python
loops run over bounces and lights, never over rays, and only live rays are carried on.
"""

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from .accel import TRANSPARENT_CAMERA, Hits
from .camera import camera_cones, generate_camera_rays, lens_camera_rays
from .cones import carries_cones, child_cone, cone_at_hits, refraction_bend
from .glossy import (
    AFTER_GLOSSY,
    GLOSSY_SPAWNED,
    GLOSSY_THRESHOLD,
    glossy_uv,
    rough_dielectric,
    rough_reflection,
)
from .interaction import offset_ray_origin, surface_interaction
from .lights import point_key
from .optics import beer_transmittance, fresnel_dielectric, fresnel_schlick, reflect, refract
from .shading import ShadingPlan, direct_lighting
from .surface import material_rows_at_hits
from .transmittance import hit_material
from .vec import as_index, dot, gather, gather_unchecked, scatter


@dataclass
class CameraSamples:
    """What one camera ray through each film position brought back."""

    rgb: np.ndarray  # (3, N) float32 linear radiance
    alpha: np.ndarray  # (N,) float32: 1 where a surface was hit, or everywhere when opaque
    depth: np.ndarray  # (N,) float32 distance along the camera axis; inf where nothing was hit
    prim: np.ndarray  # (N,) int32 triangle hit, -1 for none
    sphere: np.ndarray = None  # (N,) int32 sphere hit, -1 for none
    # What edge detection compares: the object hit (-1: none) and its shading normal.
    object_id: np.ndarray = None  # (N,) int32
    normal: np.ndarray = None  # (3, N) float32, zero where nothing was hit
    material: np.ndarray = None  # (N,) int32 material of the surface hit, -1 for none

    def take(self, rows):
        """The samples at `rows` (a slice or an index array)."""
        return CameraSamples(self.rgb[:, rows], self.alpha[rows], self.depth[rows],
                             self.prim[rows], self.sphere[rows], self.object_id[rows],
                             self.normal[:, rows], self.material[rows])


@dataclass
class RayBatch:
    """Rays of one bounce. pixel: the camera sample each ray adds to; medium: the material
    whose interior the ray travels through (-1: outside every object)."""

    origins: np.ndarray  # (3, N) float32
    directions: np.ndarray  # (3, N) float32, unit
    t_max: np.ndarray  # (N,)
    weight: np.ndarray  # (3, N) float32 throughput
    pixel: np.ndarray  # (N,) int64
    medium: np.ndarray  # (N,) int32
    refracted: np.ndarray  # (N,) bool: a refraction ray (else a reflection), for the stats
    # (N,) int8 glossy.SPECULAR_PATH / GLOSSY_SPAWNED / AFTER_GLOSSY; None in a scene without
    # glossy lobes (then nothing about them is carried or computed).
    glossy: np.ndarray = None
    # Ray cones (cones.py), None in a scene without textures: (2, N) float32 width at the
    # origin and spread angle; on arrivals, (3, N) width at the hit, spread and bend.
    cone: np.ndarray = None

    def __len__(self):
        return len(self.pixel)

    def take(self, rows):
        """The rays at `rows` (an index array or a mask); the batch itself when a mask
        keeps every ray (the throughput cut of most bounces: nine gathers saved)."""
        if isinstance(rows, np.ndarray) and rows.dtype == np.bool_ and rows.all():
            return self
        rows = as_index(rows)
        return RayBatch(*(None if a is None else gather_unchecked(a, rows)
                          for a in (self.origins, self.directions, self.t_max, self.weight,
                                    self.pixel, self.medium, self.refracted, self.glossy,
                                    self.cone)))

    def arrivals(self, rows):
        """What shading and the next bounce read of the rays at `rows` that hit something:
        weight, camera sample, medium and glossy code (the rays themselves are not
        gathered)."""
        take = gather_unchecked  # rows: the batch's hits, from flatnonzero
        return RayBatch(None, None, None, take(self.weight, rows), take(self.pixel, rows),
                        take(self.medium, rows), None,
                        None if self.glossy is None else take(self.glossy, rows),
                        None if self.cone is None else take(self.cone, rows))

    def after_glossy(self):
        """(N,) bool: rays of paths that had a glossy bounce (they take one ray per lobe)."""
        if self.glossy is None:
            return np.zeros(len(self.pixel), bool)
        return self.glossy != 0

    def descendants_glossy(self, rows=None):
        """The glossy code of specular children of the rays (at `rows`): AFTER_GLOSSY for a
        path that had a glossy bounce; None when the batch carries no codes."""
        if self.glossy is None:
            return None
        codes = self.glossy if rows is None else self.glossy[rows]
        return np.where(codes != 0, np.int8(AFTER_GLOSSY), np.int8(0)).astype(np.int8)


def trace_camera_samples(scene, accel, px, py, plan=None, lens=None, lens_depth=True):
    """Radiance along camera rays through film points (px, py), in pixels from the bottom.

    lens: None for pinhole rays, or (u, v) lens samples in [0, 1)^2 for thin-lens rays
    (camera.lens_camera_rays). Their depth is the pinhole ray's through the same film point
    (pinhole_depth) when lens_depth, else inf (the pixel keeps the depth it has), so the
    Depth pass and the depth map are the pinhole render's."""
    plan = plan or ShadingPlan(scene)
    if lens is None:
        origins, directions, t_max, cos_axis = generate_camera_rays(scene.camera, px, py)
    else:
        origins, directions, t_max, cos_axis = lens_camera_rays(scene.camera, px, py, *lens)
    n = len(px)
    hits = accel.intersect(origins, directions, t_max, kind="camera")
    hit = hits.hit
    # What the data passes see: the first surface of alpha >= PASS_ALPHA_THRESHOLD.
    seen, looked_past = (pass_surfaces(scene, accel, plan, origins, directions, t_max, hits)
                         if plan.alpha else (hits, None))
    if lens is None:
        depth = np.full(n, np.inf, np.float32)
        depth[seen.hit] = camera_depth(scene.camera, seen.t[seen.hit], cos_axis[seen.hit])
    elif lens_depth:
        depth = pinhole_depth(scene, accel, px, py)
    else:
        depth = np.full(n, np.inf, np.float32)
    transparent = scene.settings.film_transparent
    alpha = hit.astype(np.float32) if transparent else np.ones(n, np.float32)
    rgb = np.zeros((3, n), np.float32)
    normal = np.zeros((3, n), np.float32)
    material = np.full(n, -1, np.int32)
    if scene.settings.output != "DEPTH":
        camera = RayBatch(origins, directions, t_max, np.ones((3, n), np.float32),
                          np.arange(n), np.full(n, -1, np.int32), np.zeros(n, bool),
                          cone=camera_cones(scene.camera, cos_axis) if carries_cones(scene)
                          else None)
        alpha_paths = None
        if plan.alpha:  # Cycles' transparent film: alpha = 1 - what reached the world
            background = np.zeros(n, np.float32) if transparent else None
            alpha_paths = AlphaPaths(plan, scene.settings, background)
        first = trace_paths(scene, accel, plan, camera, hits, rgb,
                            primary_background=scene.world_camera and not transparent,
                            alpha_paths=alpha_paths)
        if first is not None:
            scatter(normal, np.flatnonzero(hit), first.ns)
            material[hit] = first.material
        if looked_past is not None:
            looked_past.write(normal, material)
        if alpha_paths is not None and transparent:
            alpha = np.clip(1.0 - background, 0.0, 1.0).astype(np.float32)
    elif "NORMAL" in scene.settings.passes and hit.any():
        # The depth map traces no shading, but a requested Normal pass still needs the
        # first hit's shading normal.
        first = surface_interaction(scene, accel, hits, np.flatnonzero(hit), origins,
                                    directions)
        normal[:, hit] = first.ns
        if looked_past is not None:
            looked_past.write(normal, material)
    return CameraSamples(rgb=sanitize(rgb), alpha=alpha, depth=depth, prim=seen.prim,
                         sphere=seen.sphere, object_id=object_ids(scene, seen),
                         normal=normal, material=material)


# Cycles writes the data passes (Depth, Normal, object and material ids) at a camera ray's
# first surface whose alpha reaches the view layer's Pass Alpha Threshold, 0.5 by default
# (film_write_data_passes): a cut-out leaves the depth of what is behind it.
PASS_ALPHA_THRESHOLD = 0.5


@dataclass
class LookedPast:
    """The camera rays whose data passes look past their first surface: their rows, and
    the shading normal and material of the surface they see instead (or none)."""

    rows: np.ndarray  # (k,) camera rays
    seen: np.ndarray  # (k,) bool: a surface of alpha >= PASS_ALPHA_THRESHOLD was found
    normal: np.ndarray  # (3, found) float32
    material: np.ndarray  # (found,) int32

    def write(self, normal, material):
        normal[:, self.rows] = 0.0
        material[self.rows] = -1
        found = self.rows[self.seen]
        normal[:, found] = self.normal
        material[found] = self.material


def pass_surfaces(scene, accel, plan, origins, directions, t_max, hits):
    """The hits the data passes (and edge detection) read: each camera ray's first surface
    of alpha >= PASS_ALPHA_THRESHOLD, past at most MAX_ALPHA_LAYERS others, t counted from
    the camera; and the LookedPast rays (None when every first hit is that surface: hits
    itself is returned)."""
    material = hit_material(scene, hits, accel)
    rows = np.flatnonzero(plan.alpha_materials[material] & (material >= 0))
    if len(rows) == 0:
        return hits, None
    si = surface_interaction(scene, accel, hits, rows, origins, directions)
    seen = Hits(hits.t.copy(), hits.prim.copy(), hits.u.copy(), hits.v.copy(),
                hits.sphere.copy(), hits.instance.copy())
    changed = False
    for _ in range(MAX_ALPHA_LAYERS):
        alpha = material_rows_at_hits(plan, scene, si)[plan.rows["alpha"]]
        thin = alpha < PASS_ALPHA_THRESHOLD
        if not thin.any():
            break
        changed, rows, si = True, rows[thin], si.take(thin)
        d = gather(directions, rows)
        o = offset_ray_origin(si.p, si.p_error, si.ng, d)
        travelled = seen.t[rows]
        more = accel.intersect(o, d, np.asarray(t_max[rows] - travelled, np.float32),
                               kind=TRANSPARENT_CAMERA)
        seen.t[rows] = travelled + more.t
        for name in ("prim", "u", "v", "sphere", "instance"):
            getattr(seen, name)[rows] = getattr(more, name)
        found = np.flatnonzero(more.hit)
        if len(found) == 0:
            break
        rows = rows[found]
        si = surface_interaction(scene, accel, more, found, o, d)
    if not changed:
        return hits, None
    rows = np.flatnonzero((seen.t != hits.t) | (seen.prim != hits.prim)
                          | (seen.sphere != hits.sphere) | (seen.instance != hits.instance))
    found = seen.hit[rows]
    si = surface_interaction(scene, accel, seen, rows[found], origins, directions)
    return seen, LookedPast(rows, found, si.ns, si.material)


# Pinhole rays traced only for the depth of thin-lens samples: their own kind in the stats
# (the stats line's "depth of field" stage), seeing what camera rays see.
PINHOLE_DEPTH = "pinhole depth"


def pinhole_depth(scene, accel, px, py):
    """(N,) float32 depth along the camera axis of the pinhole rays through film points
    (inf where nothing is hit): the Depth of a thin-lens sample, as the pinhole render
    writes it (docs/camera.md)."""
    origins, directions, t_max, cos_axis = generate_camera_rays(scene.camera, px, py)
    hits = accel.intersect(origins, directions, t_max, kind=PINHOLE_DEPTH)
    depth = np.full(len(px), np.inf, np.float32)
    depth[hits.hit] = camera_depth(scene.camera, hits.t[hits.hit], cos_axis[hits.hit])
    return depth


def object_ids(scene, hits):
    """The object (instance) each ray hit, -1 for none: what edge detection compares."""
    ids = np.full(len(hits.prim), -1, np.int32)
    tri = (hits.prim >= 0) & (hits.instance < 0)
    ids[tri] = scene.face_object[hits.prim[tri]]
    placed = np.flatnonzero(hits.instance >= 0)
    ids[placed] = scene.instances.object_id[hits.instance[placed]]
    sph = hits.sphere >= 0
    if sph.any():
        # Offset so a sphere and a triangle never share an id (hand-built scenes give both
        # object 0): a change of primitive kind is an edge too.
        ids[sph] = scene.spheres.object_id[hits.sphere[sph]] + SPHERE_ID_OFFSET
    return ids


SPHERE_ID_OFFSET = 1 << 24


def trace_paths(scene, accel, plan, batch, hits, rgb, primary_background=True, start=0,
                alpha_paths=None, kind=None):
    """Add to rgb (3, N camera samples) the radiance the batch's rays and all their
    reflected and refracted descendants bring back. Returns the interactions of the first
    bounce (None if nothing was hit). start: the bounce the batch's rays leave from (a
    glossy stratum's rays are traced from the bounce after the one that spawned them, the
    rays going on through alpha surfaces from the bounce they crossed at; hits is then
    None). alpha_paths: the AlphaPaths of a scene with alpha (None without). kind: the ray
    kind of the batch's first intersection, if not its reflection / refraction counts."""
    settings = scene.settings
    first = None
    for bounce in range(start, settings.max_depth + 1):
        if hits is None or bounce > start:
            kinds = kind if kind is not None and bounce == start else ray_kind_counts(batch)
            hits = accel.intersect(batch.origins, batch.directions, batch.t_max, kind=kinds)
        attenuate_inside_media(plan, batch, hits)
        miss = ~hits.hit
        unique = bounce == 0  # camera rays: one per sample, so a plain indexed add
        if (bounce or primary_background) and miss.any():
            away = np.flatnonzero(miss)  # gathers, not masks: a (3, N) mask costs 5x
            radiance = world_radiance(scene, batch.directions, away)
            splat(rgb, gather_unchecked(batch.pixel, away),
                  gather_unchecked(batch.weight, away) * radiance, unique)
        if alpha_paths is not None and bounce == 0:
            alpha_paths.reach_background(batch, miss)
        rows = np.flatnonzero(hits.hit)
        if len(rows) == 0:
            return first
        si = surface_interaction(scene, accel, hits, rows, batch.origins, batch.directions)
        first = si if first is None else first
        arriving = batch.arrivals(rows)
        if arriving.cone is not None:  # before the material rows: textures read it
            arriving.cone = cone_at_hits(scene, accel, arriving.cone, si)
        values = material_rows_at_hits(plan, scene, si)
        if alpha_paths is not None:
            si, arriving, values = alpha_paths.pass_through(
                scene, accel, plan, si, arriving, values, batch.t_max[rows] - hits.t[rows],
                rgb, bounce, primary_background)
            if si is None:  # every surface hit was a cut-out (alpha 0)
                return first
        splat(rgb, arriving.pixel,
              arriving.weight * direct_lighting(scene, accel, si, plan, values), unique)
        if not plan.bounces:
            return first
        batch = spawn_secondary_rays(si, arriving, plan, settings, values)
        if plan.glossy:
            batch = trace_glossy_lobes(scene, accel, plan, si, arriving, batch, rgb, bounce,
                                       values, alpha_paths)
        batch = batch.take(batch.weight.max(axis=0) >= settings.min_throughput)
        if len(batch) == 0:
            return first
        if bounce == settings.max_depth:
            # Rays past the depth limit return the background (documented in
            # docs/materials.md; the assignment's black is the world colour set to black).
            splat(rgb, batch.pixel, batch.weight * world_radiance(scene, batch.directions))
    return first


# Alpha surfaces a path may pass straight through (Cycles' Transparent Max Bounces, whose
# default is 8); a ray that would pass one more stops there, as in Cycles.
MAX_ALPHA_LAYERS = 8

# The ray kind of rays going on through alpha surfaces after a bounce (those of camera rays
# are TRANSPARENT_CAMERA: they see what the camera sees, as in Cycles).
TRANSPARENT = "transparent"


class AlphaPaths:
    """Alpha (Materials.alpha) along paths: a surface of alpha a is weighted by a, and the
    ray goes on straight through it with 1 - a, traced at once to the end of its path (at
    the same bounce: passing an alpha surface is no bounce). Only scenes with some alpha
    below 1 make one.

    background: (N,) float32 per camera sample, the weight that reached the world along
    camera rays and their continuations (None unless the film is transparent): the film's
    alpha is 1 - background, Cycles' transparent film."""

    def __init__(self, plan, settings, background=None, layer=0):
        self.plan, self.settings, self.background, self.layer = plan, settings, background, layer

    @staticmethod
    def kind(bounce):
        """The kind of rays continuing through alpha surfaces at `bounce`."""
        return TRANSPARENT_CAMERA if bounce == 0 else TRANSPARENT

    def reach_background(self, batch, miss):
        """Count what camera rays (and their continuations) that missed bring to the film's
        transparency."""
        if self.background is not None and miss.any():
            rows = np.flatnonzero(miss)
            np.add.at(self.background, batch.pixel[rows], batch.weight[:, rows].mean(axis=0))

    def pass_through(self, scene, accel, plan, si, arriving, values, t_left, rgb, bounce,
                     primary_background):
        """Trace the rays going on through the surfaces of alpha below 1 (weight 1 - a; not
        past MAX_ALPHA_LAYERS, nor below min_throughput), and weigh those surfaces by a.
        Returns the interactions, arrivals and material rows left to shade: all but the
        cut-outs (alpha 0), which cost no shading; (None, None, None) when none is left."""
        alpha = values[plan.rows["alpha"]]
        through = np.flatnonzero(alpha < 1.0)
        if len(through) == 0:
            return si, arriving, values
        if self.layer < MAX_ALPHA_LAYERS:
            dielectric = values[plan.rows["transmission"]] > 0.0 if plan.bounces else \
                np.zeros(len(alpha), bool)
            rays = self.continuation_rays(si, arriving, through, alpha, dielectric, t_left)
            if len(rays):
                deeper = AlphaPaths(plan, self.settings, self.background, self.layer + 1)
                trace_paths(scene, accel, plan, rays, None, rgb, primary_background,
                            start=bounce, alpha_paths=deeper, kind=self.kind(bounce))
        arriving.weight[:, through] *= alpha[through]
        shaded = np.flatnonzero(alpha > 0.0)
        if len(shaded) == 0:
            return None, None, None
        if len(shaded) == len(alpha):
            return si, arriving, values
        return si.take(shaded), arriving.take(shaded), gather(values, shaded)

    def continuation_rays(self, si, arriving, rows, alpha, dielectric, t_left):
        """The rays at `rows` going on straight past their surface, weighted 1 - a, with
        what is left of their t_max (a camera ray's clip end). Past a dielectric's surface
        a ray is in or out of its medium as a refracted ray would be (Cycles' volume stack
        follows any ray that crosses a surface); past any other it stays in its medium."""
        d = -gather(si.wo, rows)
        sub = si.take(rows, ("p", "p_error", "ng"))
        origins = offset_ray_origin(sub.p, sub.p_error, sub.ng, d)
        arr = arriving.take(rows)
        weight = arr.weight * (1.0 - alpha[rows])
        material = si.material[rows]
        crossed = np.where(arr.medium != material, material, -1)
        medium = np.where(dielectric[rows], crossed, arr.medium).astype(np.int32)
        # Passing straight through bends nothing: the cone goes on with its spread.
        rays = RayBatch(origins, d, np.asarray(t_left[rows], np.float32), weight, arr.pixel,
                        medium, np.zeros(len(rows), bool), arr.glossy, child_cone(arr.cone, 0.0))
        return rays.take(weight.max(axis=0) >= self.settings.min_throughput)


def world_radiance(scene, directions, rows=None):
    """(3, N) radiance of the world along the rays' directions (at `rows`, a mask or an
    index, when given): the environment image's, or the uniform colour as (3, 1)."""
    if scene.environment is None:
        return scene.world_color[:, None]
    return scene.environment.radiance(directions if rows is None else gather(directions, rows))


def attenuate_inside_media(plan, batch, hits):
    """Beer's law over the distance travelled inside a medium (to the hit, or to t_max)."""
    if not plan.bounces:
        return
    inside = np.flatnonzero(batch.medium >= 0)
    if len(inside) == 0:
        return
    # Gathers and row-by-row updates, not (3, N) fancy indexing (4x the cost in numpy 1.26).
    sigma = gather_unchecked(plan.absorption, gather_unchecked(batch.medium, inside))
    transmittance = beer_transmittance(sigma, gather_unchecked(hits.t, inside)).astype(np.float32)
    for c in range(3):
        batch.weight[c][inside] *= transmittance[c]


def spawn_secondary_rays(si, arriving, plan, settings, values=None):
    """Mirror reflections (weight km) and dielectric reflection and refraction (weights
    t R and t (1 - R) tint, t the dielectric lobe's weight) of the rays that arrived at si,
    as the next batch: a material with both lobes (partial transmission) spawns both.
    values: the hits' material_rows_at_hits, if the caller has them."""
    if values is None:
        values = material_rows_at_hits(plan, plan.scene, si)
    mat = spawn_material(plan, values)
    d = -si.wo
    glass = mat.transmission > 0.0
    mirror = mat.mirror.max(axis=0) > 0.0
    if mat.roughness is not None:  # rough lobes are trace_glossy_lobes' rays
        smooth = mat.roughness <= GLOSSY_THRESHOLD
        glass &= smooth
        mirror &= smooth
    parts = []
    if mirror.any():
        rows = np.flatnonzero(mirror)
        sub = si.take(rows, SPAWN_FIELDS)
        parts.append(reflection_rays(sub, gather_unchecked(d, rows), arriving.take(rows),
                                     gather_unchecked(mat.mirror, rows)))
    if glass.any():
        rows = np.flatnonzero(glass)
        parts += dielectric_rays(si.take(rows, SPAWN_FIELDS), gather_unchecked(d, rows),
                                 arriving.take(rows),
                                 mat.ior[rows], si.material[rows], settings.fresnel,
                                 *lobe_weights(mat, rows))
    return concatenate_batches(parts)


def lobe_weights(mat, rows):
    """The dielectric lobe's weight (N,), refraction tint and reflection tint (3, N) at
    `rows`, each None where no material of the scene has one below 1 (nothing multiplied:
    clear glass as before)."""
    return (None if mat.partial is None else mat.partial[rows],
            None if mat.tint is None else gather_unchecked(mat.tint, rows),
            None if mat.reflection_tint is None else gather_unchecked(mat.reflection_tint, rows))


def trace_glossy_lobes(scene, accel, plan, si, arriving, batch, rgb, bounce, values=None,
                       alpha_paths=None):
    """The glossy lobes (Roughness above GLOSSY_THRESHOLD) of the rays that arrived at si.

    A ray whose path had a glossy bounce already takes one ray per lobe, as path tracers do:
    they join `batch`, the next bounce's rays, which is returned. A ray at its path's first
    glossy bounce takes k x k stratified rays (k = glossy_samples), keyed by the shaded point
    like the light samples; each stratum's rays and their descendants are traced to the end
    here, into a buffer of their own that adds 1 / k^2 of itself to rgb, so at most one
    stratum's tree is in memory and min_throughput compares a ray's estimate of its lobe,
    not its 1 / k^2 share. Rays below min_throughput are not spawned."""
    settings = scene.settings
    if values is None:
        values = material_rows_at_hits(plan, scene, si)
    mat = spawn_material(plan, values)
    rough = (mat.roughness > GLOSSY_THRESHOLD) & (
        (mat.transmission > 0.0) | (mat.mirror.max(axis=0) > 0.0))
    if not rough.any():
        return batch
    later = rough & arriving.after_glossy()
    if later.any():
        rows = np.flatnonzero(later)
        batch = concatenate_batches([batch] + glossy_lobe_rays(
            si, arriving, mat, rows, plan, settings, bounce, 0, 1))
    first = np.flatnonzero(rough & ~later)
    if len(first) == 0:
        return batch
    k = plan.glossy_samples
    share = np.float32(1.0 / (k * k))
    key = point_key(si.p[:, first])
    for stratum in range(k * k):
        rays = concatenate_batches(glossy_lobe_rays(si, arriving, mat, first, plan, settings,
                                                    bounce, stratum, k, key))
        rays = rays.take(rays.weight.max(axis=0) >= settings.min_throughput)
        if len(rays) == 0:
            continue
        radiance = np.zeros_like(rgb)
        if bounce == settings.max_depth:  # past the depth limit: the background
            splat(radiance, rays.pixel, rays.weight * world_radiance(scene, rays.directions))
        else:
            trace_paths(scene, accel, plan, rays, None, radiance, start=bounce + 1,
                        alpha_paths=alpha_paths)
        rgb += radiance * share
    return batch


def glossy_lobe_rays(si, arriving, mat, rows, plan, settings, bounce, stratum, k, key=None):
    """One ray per glossy lobe (stratum `stratum` of k x k) of the interactions at `rows`:
    GGX reflection weighted km G2 / G1 on mirrors, and on glass the Fresnel-weighted
    reflection and refraction about one microfacet normal (glossy.py). Rays that would
    leave on the wrong side of the surface, or carry nothing, are not spawned."""
    sub = si.take(rows, SPAWN_FIELDS + ("wo",))
    arr = arriving.take(rows)
    material = si.material[rows]
    key = point_key(sub.p) if key is None else key
    u, v = glossy_uv(plan.seed, key, stratum, k, bounce)
    roughness = mat.roughness[rows]
    alpha = roughness * roughness
    d = -sub.wo
    n = np.where(dot(d, sub.ns) < 0.0, sub.ns, sub.ng)
    glass = mat.transmission[rows] > 0.0
    metallic = mat.mirror[:, rows].max(axis=0) > 0.0
    parts = []
    if metallic.any():
        metal = np.flatnonzero(metallic)
        wi, ratio, valid = rough_reflection(gather(d, metal), gather(n, metal),
                                            gather(sub.ng, metal), alpha[metal], u[metal],
                                            v[metal])
        weight = arr.weight[:, metal] * gather(mat.mirror, rows[metal]) * ratio
        parts.append(lobe_batch(sub, arr, metal, wi, weight, valid, arr.medium[metal],
                                refracted=False))
    if glass.any():
        g = np.flatnonzero(glass)
        ior = mat.ior[rows[g]]
        entering = arr.medium[g] != material[g]
        eta_i = np.where(entering, np.float32(1.0), ior)
        eta_t = np.where(entering, ior, np.float32(1.0))
        (r_dir, r_weight, r_valid), (t_dir, t_weight, t_valid) = rough_dielectric(
            gather(d, g), gather(n, g), gather(sub.ng, g), alpha[g], eta_i, eta_t,
            settings.fresnel, u[g], v[g])
        weight = arr.weight[:, g]
        partial, tint, reflection_tint = lobe_weights(mat, rows[g])
        if partial is not None:
            r_weight, t_weight = r_weight * partial, t_weight * partial
        if tint is not None:
            t_weight, r_weight = t_weight * tint, r_weight * reflection_tint
        inside = np.where(entering, arr.medium[g], material[g]).astype(np.int32)
        crossed = np.where(entering, material[g], -1).astype(np.int32)
        parts.append(lobe_batch(sub, arr, g, r_dir, weight * r_weight, r_valid, inside,
                                refracted=False))
        parts.append(lobe_batch(sub, arr, g, t_dir, weight * t_weight, t_valid, crossed,
                                refracted=True))
    return parts


def lobe_batch(sub, arr, rows, directions, weight, valid, medium, refracted):
    """The glossy rays of interactions `rows` of sub that are `valid` and carry light."""
    keep = np.flatnonzero(valid & (weight.max(axis=0) > 0.0))
    at = rows[keep]
    directions = gather(directions, keep)
    origins = offset_ray_origin(gather(sub.p, at), gather(sub.p_error, at), gather(sub.ng, at),
                                directions)
    n = len(keep)
    # Cones: the glossy lobe's own spread is not added (docs/materials.md, Texture filtering).
    return RayBatch(origins, directions, np.full(n, np.inf, np.float32), gather(weight, keep),
                    arr.pixel[at], medium[keep].astype(np.int32), np.full(n, refracted),
                    np.full(n, GLOSSY_SPAWNED, np.int8),
                    child_cone(arr.cone, 0.0 if refracted else 2.0, at))


def spawn_material(plan, values):
    """The mirror colour, dielectric weight (and, where the scene has them, its partial
    weight and tint), IOR and roughness at each hit, from its material_rows_at_hits."""
    rows = plan.rows

    def row(name):
        return None if rows.get(name) is None else values[rows[name]]
    transmission = row("transmission")
    return SimpleNamespace(mirror=row("mirror"), transmission=transmission, ior=row("ior"),
                           roughness=row("roughness"), tint=row("transmission_tint"),
                           reflection_tint=row("reflection_tint"),
                           partial=transmission if plan.partial_transmission else None)


# What the reflection and refraction stages read of an interaction.
SPAWN_FIELDS = ("p", "p_error", "ng", "ns", "t")


def reflection_rays(si, d, arriving, weight, medium=None):
    """Mirror rays about the shading normal (the geometric one where the shading normal
    would send the ray below the surface)."""
    r = reflect(d, si.ns)
    below = dot(r, si.ng) <= 0.0
    if below.any():
        r[:, below] = reflect(d[:, below], si.ng[:, below])
    origins = offset_ray_origin(si.p, si.p_error, si.ng, r)
    return RayBatch(origins, r, np.full(len(si.t), np.inf, np.float32),
                    arriving.weight * weight, arriving.pixel,
                    arriving.medium if medium is None else medium,
                    np.zeros(len(si.t), bool), arriving.descendants_glossy(),
                    child_cone(arriving.cone))


def dielectric_rays(si, d, arriving, ior, material, fresnel, partial=None, tint=None,
                    reflection_tint=None):
    """Snell refraction and Fresnel-weighted reflection at a dielectric, both times the
    lobe's weight `partial` (N,), the refraction times its `tint` and the reflection times
    `reflection_tint` (3, N) where given.

    Entering or leaving is decided by the medium the ray travels in (the glass whose inside
    it is in), not by triangle winding: flipped normals and mirrored objects refract like
    the originals. Snell's law is evaluated about the normal on the ray's side (si.ng faces
    the ray whatever the winding). Camera rays start outside every object.
    """
    entering = arriving.medium != material
    eta_i = np.where(entering, np.float32(1.0), ior)
    eta_t = np.where(entering, ior, np.float32(1.0))
    # The shading normal, unless the ray arrives behind it (near a smooth silhouette), where
    # cos_i would turn negative and the Fresnel weights leave [0, 1].
    n = np.where(dot(d, si.ns) < 0.0, si.ns, si.ng)
    t_dir, cos_t, tir = refract(d, n, eta_i / eta_t)
    wrong_side = ~tir & (dot(t_dir, si.ng) >= 0.0)
    if wrong_side.any():  # the shading normal bent the ray back out: refract about ng
        n = np.where(wrong_side, si.ng, n)
        t_dir, cos_t, tir = refract(d, n, eta_i / eta_t)
    cos_i = -dot(d, n)
    fresnel_equation = fresnel_dielectric if fresnel == "EXACT" else fresnel_schlick
    reflectance = np.clip(fresnel_equation(cos_i, cos_t, eta_i, eta_t, tir), 0.0, 1.0
                          ).astype(np.float32)
    # Reflected light stays in the medium the ray came from; refracted light crosses over.
    inside = np.where(entering, arriving.medium, material)
    transmitted = 1.0 - reflectance
    if partial is not None:
        reflectance, transmitted = reflectance * partial, transmitted * partial
    reflected = reflection_rays(si, d, arriving, reflectance if reflection_tint is None
                                else reflectance * reflection_tint, medium=inside)
    rows = np.flatnonzero(~tir)
    crossed = np.where(entering, material, -1)[rows].astype(np.int32)
    sub = si.take(rows, ("p", "p_error", "ng"))
    t_dir = gather_unchecked(t_dir, rows)
    origins = offset_ray_origin(sub.p, sub.p_error, sub.ng, t_dir)
    cone = None if arriving.cone is None else child_cone(
        arriving.cone, refraction_bend(eta_i / eta_t, cos_i, cos_t)[rows], rows)
    weight = gather_unchecked(arriving.weight, rows) * transmitted[rows]
    if tint is not None:
        weight *= gather_unchecked(tint, rows)
    refracted = RayBatch(origins, t_dir, np.full(len(rows), np.inf, np.float32), weight,
                         arriving.pixel[rows], crossed, np.ones(len(rows), bool),
                         arriving.descendants_glossy(rows), cone)
    return [reflected, refracted]


def concatenate_batches(parts):
    fields = ("origins", "directions", "t_max", "weight", "pixel", "medium", "refracted")
    if len(parts) == 1:  # one kind of secondary ray (a mirror bounce): nothing to join
        return parts[0]
    if not parts:
        return RayBatch(np.zeros((3, 0), np.float32), np.zeros((3, 0), np.float32),
                        np.zeros(0, np.float32), np.zeros((3, 0), np.float32),
                        np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros(0, bool))
    batch = RayBatch(*(np.concatenate([getattr(p, f) for p in parts], axis=-1)
                       for f in fields))
    if any(p.glossy is not None for p in parts):  # codes only in scenes with glossy lobes
        batch.glossy = np.concatenate([np.zeros(len(p), np.int8) if p.glossy is None
                                       else p.glossy for p in parts])
    if any(p.cone is not None for p in parts):  # cones only in scenes with textures
        batch.cone = np.concatenate([np.zeros((2, len(p)), np.float32) if p.cone is None
                                     else p.cone for p in parts], axis=-1)
    return batch


def ray_kind_counts(batch):
    refracted = int(np.count_nonzero(batch.refracted))
    if batch.glossy is None:
        return {"reflection": len(batch) - refracted, "refraction": refracted}
    glossy = batch.glossy == GLOSSY_SPAWNED
    glossy_refracted = int(np.count_nonzero(glossy & batch.refracted))
    glossy_reflected = int(np.count_nonzero(glossy)) - glossy_refracted
    return {"reflection": len(batch) - refracted - glossy_reflected,
            "refraction": refracted - glossy_refracted,
            "glossy reflection": glossy_reflected, "glossy refraction": glossy_refracted}


def splat(rgb, pixel, radiance, unique=False):
    """rgb[:, pixel] += radiance; pixels may repeat (a split ray adds twice) unless unique."""
    if unique:
        for c in range(3):  # row by row: a 2-D fancy add costs three times as much
            rgb[c][pixel] += radiance[c]
        return
    n = rgb.shape[1]
    for c in range(3):
        rgb[c] += np.bincount(pixel, weights=radiance[c], minlength=n).astype(np.float32)


def camera_depth(camera, t, cos_axis):
    """Distance along the camera's viewing axis (Cycles' Depth): the ray distance from the
    camera, clip start included, times the cosine to the axis."""
    start = camera.clip_start / (1.0 if camera.orthographic else cos_axis)
    return (t + start) * cos_axis


def sanitize(rgb):
    """No NaN or Inf ever reaches the film: such a sample becomes black, and negative
    radiance is clipped (the tests expect neither to occur)."""
    return np.maximum(np.nan_to_num(rgb, nan=0.0, posinf=0.0, neginf=0.0), np.float32(0.0))
