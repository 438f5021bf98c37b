"""Work scheduling: the frame is cut into bands of rows, traced by a small pool of threads.

Bands bound the memory of a work item (about `chunk_rays` camera rays each), give the
progress bar and `update_result` something to show, and are the unit of cancellation: a stop
request is honoured between bands, so Esc takes at most the time of the bands in flight.
Embree's `run()` and numpy's large array operations release the GIL, so two threads keep
two cores busy.
"""

import os
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass

from .accel import Accelerator
from .camera import tile_pixel_centres
from .film import Film
from .integrate import trace_camera_samples
from .shading import ShadingPlan


@dataclass
class Tile:
    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def size(self):
        return self.x1 - self.x0, self.y1 - self.y0


def split_into_bands(region, chunk_rays):
    """Bands of whole rows of the region, each about chunk_rays pixels."""
    x0, y0, x1, y1 = region
    rows = max(1, int(chunk_rays) // max(1, x1 - x0))
    return [Tile(x0, y, x1, min(y + rows, y1)) for y in range(y0, y1, rows)]


def thread_count(requested):
    return max(1, int(requested) if requested and requested > 0 else (os.cpu_count() or 1))


class TileRenderer:
    """Renders a SceneData band by band into a Film."""

    def __init__(self, scene, record_rays=False):
        self.scene = scene
        start = time.perf_counter()
        self.accel = Accelerator(scene, record_rays=record_rays)
        self.build_seconds = time.perf_counter() - start
        self.plan = ShadingPlan(scene)
        self.film = Film(scene.camera.region)
        self.tiles = split_into_bands(scene.camera.region, scene.settings.chunk_rays)
        self.render_seconds = 0.0
        self.finished_tiles = 0
        self.done = []  # the finished tiles, in order of completion
        self.cancelled = False

    def render_tile(self, tile):
        px, py = tile_pixel_centres(tile.x0, tile.y0, tile.x1, tile.y1)
        samples = trace_camera_samples(self.scene, self.accel, px, py, self.plan)
        self.film.add_stratum(self.film.band(tile.y0, tile.y1), samples)
        return tile

    def run(self, on_tile=None, should_stop=None):
        """Trace every band; call on_tile(tile) on the calling thread as each one finishes.
        Stops early, keeping what is done, when should_stop() returns True."""
        start = time.perf_counter()
        threads = thread_count(self.scene.settings.threads)
        pending = list(reversed(self.tiles))
        with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="lumina") as pool:
            in_flight = set()
            while pending or in_flight:
                stop = should_stop is not None and should_stop()
                if stop:
                    self.cancelled = True
                    pending.clear()
                while pending and len(in_flight) < threads:
                    in_flight.add(pool.submit(self.render_tile, pending.pop()))
                if not in_flight:
                    break
                done, in_flight = wait(in_flight, timeout=0.1, return_when=FIRST_COMPLETED)
                for future in done:
                    tile = future.result()
                    self.finished_tiles += 1
                    self.done.append(tile)
                    if on_tile is not None:
                        on_tile(tile)
        self.render_seconds = time.perf_counter() - start
        return self.film

    @property
    def progress(self):
        return self.finished_tiles / max(1, len(self.tiles))


def render_scene(scene, **kwargs):
    """Render a SceneData to a Film (what the tests and the benchmark call)."""
    renderer = TileRenderer(scene, **kwargs)
    renderer.run()
    return renderer
