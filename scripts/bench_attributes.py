"""The cost of surface attributes (issue 14 item 1): Suzanne subdivided to about 1M
triangles (3M corners) exported with materials that read nothing, a UV map, a UV map and
its MikkTSpace tangents, a byte colour attribute on points, and generated + object
coordinates; export seconds (best of the alternated rounds) and what each adds per million
corners, the SceneData's bytes and the export's peak of traced allocations; then
hit_attributes' interpolation per million hits.

    .venv/bin/python -m scripts.bench_attributes [--quick]
"""

import argparse
import time
import tracemalloc
from types import SimpleNamespace

import bpy
import numpy as np

from engine.tracer.attributes import hit_attributes
from scripts.machine import machine_line
from tests.support import scenes
from tests.support.blender import register_addon


def link_reader(tree, bsdf, kind):
    """Make the material read one more kind of attribute."""
    nodes, links = tree.nodes, tree.links
    if kind == "uv":
        links.new(nodes.new("ShaderNodeTexImage").outputs[0], bsdf.inputs["Base Color"])
    elif kind == "tangent":
        links.new(nodes.new("ShaderNodeNormalMap").outputs[0], bsdf.inputs["Normal"])
    elif kind == "colour":
        colour = nodes.new("ShaderNodeVertexColor")
        colour.layer_name = "Paint"
        links.new(colour.outputs[0], bsdf.inputs["Emission Color"])
    elif kind == "coordinates":
        coords = nodes.new("ShaderNodeTexCoord")
        links.new(coords.outputs["Generated"], bsdf.inputs["Coat Tint"])
        links.new(coords.outputs["Object"], bsdf.inputs["Sheen Tint"])


VARIANTS = {"nothing read": (), "UV map": ("uv",), "UV map + tangents": ("uv", "tangent"),
            "byte colour on points": ("colour",), "generated + object": ("coordinates",)}


def materials(suzanne):
    """One material per variant, all on the scene (assigned in turn)."""
    made = {}
    for name, kinds in VARIANTS.items():
        material = scenes.diffuse_material(name, (0.8, 0.5, 0.3))
        for kind in kinds:
            link_reader(material.node_tree, material.node_tree.nodes["Principled BSDF"], kind)
        made[name] = material
    mesh = suzanne.data
    paint = mesh.color_attributes.new("Paint", "BYTE_COLOR", "POINT")
    paint.data.foreach_set("color_srgb", np.random.default_rng(0).uniform(
        0, 1, len(paint.data) * 4))
    return made


def export_once(addon, measure_memory=False):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    if measure_memory:
        tracemalloc.start()
    start = time.perf_counter()
    data = addon.engine.export.export_scene(depsgraph)
    seconds = time.perf_counter() - start
    peak = 0
    if measure_memory:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return data, seconds, peak


def best_of(function, repeats=3):
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def reader_seconds(addon, obj, repeats=3):
    """read_corner_attributes of each key alone on the evaluated mesh (best of runs), and
    for the tangents their parts: Blender's calc_tangents, then the per-corner reads."""
    export = addon.engine.export
    mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    local = export.meshes.read_mesh_triangles(mesh)
    rows = {}
    for key in ("uv:", "tangent:", "color:Paint", "generated", "object"):
        rows[key] = best_of(lambda key=key: export.attributes.read_corner_attributes(
            mesh, local, {key}, export.ExportReport(), obj.name), repeats)
    rows["(of tangent:) calc_tangents alone"] = best_of(
        lambda: (mesh.calc_tangents(uvmap="UVMap"), mesh.free_tangents()), repeats)
    return rows, 3 * len(local["faces"])


def interpolation_seconds(data, key, coherent, hits=1_000_000, repeats=3):
    """hit_attributes of one key at random hits on the exported triangles (coherent: in
    triangle order, as neighbouring camera rays hit neighbouring triangles), best of runs."""
    rng = np.random.default_rng(1)
    b = rng.uniform(0, 0.5, (2, hits)).astype(np.float32)
    ns = np.zeros((3, hits), np.float32)
    ns[2] = 1.0
    prim = rng.integers(0, len(data.faces), hits).astype(np.int32)
    si = SimpleNamespace(prim=np.sort(prim) if coherent else prim, b=b, ns=ns, instance=None)
    return best_of(lambda: hit_attributes(data, si, [key]), repeats)


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="62k triangles, one round")
    args = parser.parse_args()
    addon = register_addon()
    scenes.build_dense_suzanne(320, 180, levels=3 if args.quick else 5)
    suzanne = bpy.data.objects["Suzanne"]
    made = materials(suzanne)
    rounds = 1 if args.quick else 3
    times = {name: [] for name in VARIANTS}
    export_once(addon)  # warm-up: the first export pays for evaluating the subdivision
    for _ in range(rounds):
        for name in VARIANTS:
            suzanne.data.materials[0] = made[name]
            times[name].append(export_once(addon)[1])
    rows = {}
    for name in VARIANTS:
        suzanne.data.materials[0] = made[name]
        data, _, peak = export_once(addon, measure_memory=True)
        rows[name] = (min(times[name]), peak, data)
    corners = 3 * len(rows["nothing read"][2].faces)
    millions = corners / 1e6
    print(f"\n## Surface attribute export ({machine_line()})\n")
    print(f"Dense Suzanne and a ground, {len(rows['nothing read'][2].faces)} triangles "
          f"({corners / 1e6:.2f} M corners); export_scene best of {rounds} alternated "
          "rounds; peak: tracemalloc's peak during the export (numpy arrays included).\n")
    print("| material reads | export s | added s per M corners | SceneData MB per M corners"
          " | export peak MB |")
    print("|---|---|---|---|---|")
    base = rows["nothing read"][0]
    for name, (seconds, peak, data) in rows.items():
        stored = sum(v.nbytes for v in data.corner_attributes.values()) / 1e6
        print(f"| {name} | {seconds:.3f} | {(seconds - base) / millions:.3f} | "
              f"{stored / millions:.1f} | {peak / 1e6:.0f} |")
    readers, reader_corners = reader_seconds(addon, suzanne)
    print(f"\nread_corner_attributes of one key on Suzanne's evaluated mesh "
          f"({reader_corners / 1e6:.2f} M corners), best of 3:\n")
    print("| key | s | s per M corners |")
    print("|---|---|---|")
    for key, seconds in readers.items():
        print(f"| {key} | {seconds:.3f} | {seconds / (reader_corners / 1e6):.3f} |")
    data = rows["UV map + tangents"][2]
    print("\nhit_attributes at 1M random hits on the exported triangles, best of 3:\n")
    print("| hit_attributes key | s per M random hits | s per M hits in triangle order |")
    print("|---|---|---|")
    for key in ("uv:", "tangent:"):
        print(f"| {key} | {interpolation_seconds(data, key, False):.3f} | "
              f"{interpolation_seconds(data, key, True):.3f} |")


if __name__ == "__main__":
    main()
