"""Worker processes from Blender: scene.lumina.threads sets how many trace an F12 (the pool
is kept between renders), the Performance panel says what F12 renders with, and a pool
that cannot start is reported while the render finishes on threads."""

import bpy
import numpy as np

from tests.support.blender import draw_panel, load_addon
from tests.support.cycles import ensure_lumina, render_linear, stats
from tests.support.scenes import build_showcase


def workers_module():
    return load_addon().engine.tracer.workers


def test_threads_sets_the_worker_count_and_the_pool_is_kept(tmp_path):
    ensure_lumina()
    scene = build_showcase(96, 54)
    scene.lumina.threads = 2
    first = render_linear(scene, tmp_path / "a.exr", "LUMINA")
    pool = workers_module()._POOL
    assert pool is not None and pool.count == 2 and pool.healthy()
    again = render_linear(scene, tmp_path / "b.exr", "LUMINA")
    assert workers_module()._POOL is pool and pool.built == [False, False]
    np.testing.assert_array_equal(first, again)
    scene.lumina.threads = 1
    one = render_linear(scene, tmp_path / "c.exr", "LUMINA")
    assert workers_module()._POOL.count == 1
    np.testing.assert_array_equal(first, one)
    assert not stats()["cancelled"]
    # Blender's CPU where each phase of the F12 ended (scripts/bench_workers.py's split).
    marks = stats()["cpu_marks"]
    assert list(marks) == ["entry", "exported", "built", "traced"]
    assert sorted(marks.values()) == list(marks.values()) and marks["traced"] > marks["entry"]


def test_the_performance_panel_shows_the_choice():
    ensure_lumina()
    panels = load_addon().ui.render_panels
    scene = bpy.context.scene
    scene.lumina.threads, scene.lumina.cluster = 2, ""
    _, log = draw_panel(panels.LUMINA_PT_performance, scene=scene)
    assert [e[1] for e in log if e[0] == "prop"] == ["threads", "cluster"]
    assert ("label", "2 worker processes", True, None) in log
    scene.lumina.threads = 1
    assert ("label", "1 worker process", True, None) in draw_panel(
        panels.LUMINA_PT_performance, scene=scene)[1]
    scene.lumina.cluster = "tcp://10.0.0.5:8786"
    assert ("label", "Dask cluster at tcp://10.0.0.5:8786", True, None) in draw_panel(
        panels.LUMINA_PT_performance, scene=scene)[1]
    scene.lumina.cluster, scene.lumina.threads = "", 0


def test_workers_that_cannot_start_are_reported_and_threads_render(tmp_path, monkeypatch,
                                                                   capfd):
    ensure_lumina()
    workers = workers_module()
    workers.shutdown_pool()
    scene = build_showcase(64, 36)
    scene.lumina.threads = 2
    reference = render_linear(scene, tmp_path / "threads.exr", "LUMINA")
    workers.shutdown_pool()

    def cannot_start(count):
        raise RuntimeError("a worker process exited with code 1 while starting")
    monkeypatch.setattr(load_addon().engine.final_render, "worker_pool", cannot_start)
    capfd.readouterr()
    image = render_linear(scene, tmp_path / "fallback.exr", "LUMINA")
    import ctypes
    ctypes.CDLL(None).fflush(None)  # Blender prints reports with C stdio
    printed = capfd.readouterr()
    assert "worker processes could not start" in printed.out + printed.err
    np.testing.assert_array_equal(image, reference)


def test_a_band_is_written_again_at_most_every_refresh_and_once_at_the_end(monkeypatch):
    final_render = load_addon().engine.final_render
    monkeypatch.setattr(final_render, "REFRESH", 60.0)
    band = load_addon().engine.tracer.bands.Band
    written = []
    shown = final_render.ShownBands(lambda b: written.append(b.y0))
    a, b = band(0, 0, 8, 4), band(0, 4, 8, 8)
    shown.changed(a)  # a first pass: shown at once
    shown.changed(a)  # a refinement within REFRESH: held back
    shown.changed(b)
    shown.changed(a)
    assert written == [0, 4]
    shown.flush()
    shown.flush()
    assert written == [0, 4, 0] and shown.writes == 3


def test_held_back_refinements_reach_the_render_result(tmp_path, monkeypatch):
    ensure_lumina()
    final_render = load_addon().engine.final_render
    scene = build_showcase(96, 54)
    scene.lumina.threads = 2
    monkeypatch.setattr(final_render, "REFRESH", 0.0)  # every refinement written
    every = render_linear(scene, tmp_path / "every.exr", "LUMINA")
    assert stats()["refined_pixels"] > 0
    monkeypatch.setattr(final_render, "REFRESH", 1e9)  # only the first pass, then flush
    held = render_linear(scene, tmp_path / "held.exr", "LUMINA")
    np.testing.assert_array_equal(held, every)
