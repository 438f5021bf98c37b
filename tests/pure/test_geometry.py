"""The export's maths that lives in the tracer (tracer/geometry.py, tracer/camera.py), tested
without Blender: triangle validity, instances placed in world space, normals under a matrix,
the render border and the resolution percentage in Blender's own arithmetic."""

import numpy as np

from engine.tracer.camera import border_region, scaled_resolution
from engine.tracer.geometry import (
    flat_corner_normals,
    merge_instances,
    transform_normals,
    valid_triangles,
)

SQUARE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float64)
SQUARE_FACES = np.array([[0, 1, 2], [0, 2, 3]], np.int32)


def local_arrays(positions, faces, normals=None, material_index=None):
    """Object-space arrays as export/meshes.py's read_mesh_triangles makes them."""
    faces = np.asarray(faces, np.int32)
    return {"positions": np.asarray(positions, np.float64), "faces": faces,
            "material_index": (np.zeros(len(faces), np.int32) if material_index is None
                               else np.asarray(material_index, np.int32)),
            "valid": valid_triangles(np.asarray(positions, np.float64), faces),
            "normals": normals}


def test_valid_triangles_drop_zero_area_and_non_finite_vertices():
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0], [np.nan, 0, 0],
                          [0, 0, np.inf]], np.float64)
    faces = np.array([[0, 1, 2],    # a right triangle
                      [0, 1, 3],    # collinear: zero area
                      [0, 0, 2],    # a repeated corner
                      [0, 1, 4],    # NaN corner
                      [5, 1, 2]],   # infinite corner
                     np.int32)
    assert valid_triangles(positions, faces).tolist() == [True, False, False, False, False]
    finite = positions[:4]
    assert valid_triangles(finite, faces[:3]).tolist() == [True, False, False]


def test_normals_transform_by_the_inverse_transpose():
    # A shear: normals by the matrix itself would tilt off the sheared plane.
    shear = np.array([[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    normal = np.array([[0.0, 1.0, 0.0]], np.float32)  # of the plane y = 0
    tangent = shear @ np.array([1.0, 0.0, 0.0])  # a vector in the sheared plane
    n = transform_normals(normal, shear)[0]
    assert abs(np.dot(n, tangent)) < 1e-6 and abs(np.linalg.norm(n) - 1.0) < 1e-6
    # A zero scale does not raise (its triangles are dropped anyway).
    assert np.isfinite(transform_normals(normal, np.zeros((3, 3)))).all()


def test_merge_instances_places_mirrors_and_drops():
    flat = local_arrays(SQUARE, SQUARE_FACES, material_index=[0, 1])
    translate = np.eye(4)
    translate[:3, 3] = (10.0, 0.0, 0.0)
    mirror = np.diag([-1.0, 1.0, 1.0, 1.0])
    singular = np.diag([0.0, 1.0, 1.0, 1.0])
    slots = np.array([3, 5], np.int32)
    vertices, faces, materials, normals, objects, dropped = merge_instances(
        [(flat, translate, slots, 0), (flat, mirror, slots[:1], 1), (flat, singular, slots, 2)])
    assert dropped == 2  # the singular instance's two triangles
    assert vertices.dtype == np.float32 and faces.dtype == np.int32
    np.testing.assert_array_equal(vertices[:4], SQUARE + (10.0, 0.0, 0.0))
    np.testing.assert_array_equal(vertices[4:8], SQUARE * (-1.0, 1.0, 1.0))
    # The mirrored instance's winding is reversed, so its geometric normal stays +z.
    np.testing.assert_array_equal(faces[2:], SQUARE_FACES[:, ::-1] + 4)
    corner = vertices[faces]
    geometric = np.cross(corner[:, 1] - corner[:, 0], corner[:, 2] - corner[:, 0])
    assert (geometric[:, 2] > 0).all()
    # Material indices past the slots clamp to the last slot; objects per triangle.
    assert materials.tolist() == [3, 5, 3, 3] and objects.tolist() == [0, 0, 1, 1]
    assert normals is None  # no smooth mesh: no corner normals at all


def test_merge_instances_gives_flat_meshes_face_normals_beside_smooth_ones():
    smooth = local_arrays(SQUARE, SQUARE_FACES,
                          normals=("vertex", np.tile([0.0, 0.0, 1.0], (4, 1)).astype(np.float32)))
    tilted = local_arrays(SQUARE, SQUARE_FACES)
    rotate = np.eye(4)
    rotate[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]  # 90 degrees about x
    _, _, _, normals, _, _ = merge_instances([(smooth, np.eye(4), np.zeros(1, np.int32), 0),
                                              (tilted, rotate, np.zeros(1, np.int32), 1)])
    assert normals.shape == (4, 3, 3)
    np.testing.assert_allclose(normals[:2].reshape(-1, 3), [[0, 0, 1]] * 6, atol=1e-7)
    # The flat square turned into the x-z plane: its face normal, -y, at every corner.
    np.testing.assert_allclose(normals[2:].reshape(-1, 3), [[0, -1, 0]] * 6, atol=1e-7)
    np.testing.assert_allclose(flat_corner_normals(SQUARE, SQUARE_FACES).reshape(-1, 3),
                               [[0, 0, 1]] * 6)


def test_empty_scene_merges_to_empty_arrays():
    vertices, faces, materials, normals, objects, dropped = merge_instances([])
    assert vertices.shape == (0, 3) and faces.shape == (0, 3) and dropped == 0
    assert len(materials) == len(objects) == 0 and normals is None


def test_resolution_percentage_in_blender_integer_arithmetic():
    # BKE_render_resolution: 100 * 29 // 100 = 29, where 100 * 0.29 = 28.999... in floats.
    assert scaled_resolution(100, 100, 29) == (29, 29)
    assert scaled_resolution(1920, 1080, 50) == (960, 540)
    assert scaled_resolution(3, 3, 1) == (1, 1)  # never below one pixel


def test_border_region_in_blender_pixel_edges():
    # Float border x int size, truncated (render_init_from_main).
    assert border_region((0.25, 0.75), (0.1, 0.9), 200, 100) == (50, 10, 150, 90)
    assert border_region((1 / 3, 2 / 3), (0.0, 1.0), 100, 10) == (33, 0, 66, 10)
    # An empty border renders the whole frame.
    assert border_region((0.5, 0.5), (0.0, 1.0), 64, 48) == (0, 0, 64, 48)
