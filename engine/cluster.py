"""F12 on a Dask cluster (scene.lumina.cluster: a scheduler address): the client side.

connect() reaches the scheduler with a short timeout and uploads the tracer package to the
workers (distributed's UploadDirectory, as `lumina_tracer`), so a cluster worker needs only
Python with numpy, embreex and distributed. ClusterRenderer scatters the packed scene to
every worker once (broadcast), sends each band and refinement as a task of
tracer/remote.py's trace_item, writes each result into this process's film as it arrives
(the render window shows it) and cancels what is left on Esc. docs/workers.md.
"""

import importlib.util
import shutil
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

from .tracer.accel import RayStats
from .tracer.bands import BandRenderer, build_tracing, effective_mode
from .tracer.remote import put_film_parts
from .tracer.shared import pack
from .tracer.workers import WORKER_PACKAGE

TRACER_DIR = Path(__file__).resolve().parent / "tracer"
CONNECT_SECONDS = 5.0
POLL = 0.05


def remote_module():
    """This process's copy of the tracer imported as `lumina_tracer`: the task function is
    pickled by reference to it, the name the cluster's workers import."""
    name = f"{WORKER_PACKAGE}.remote"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            WORKER_PACKAGE, TRACER_DIR / "__init__.py",
            submodule_search_locations=[str(TRACER_DIR)])
        package = importlib.util.module_from_spec(spec)
        sys.modules[WORKER_PACKAGE] = package
        spec.loader.exec_module(package)
        importlib.import_module(name)
    return sys.modules[name]


def connect(address):
    """A distributed.Client of the scheduler at `address`, the tracer uploaded to its
    workers; RuntimeError with what to check when it cannot be reached."""
    from distributed import Client
    from distributed.diagnostics.plugin import UploadDirectory

    try:
        client = Client(address, timeout=CONNECT_SECONDS)
    except (OSError, TimeoutError, ValueError) as error:
        raise RuntimeError(
            f"could not reach the Dask scheduler at '{address}' within "
            f"{CONNECT_SECONDS:.0f} s ({type(error).__name__}); check that the scheduler "
            "runs, that the address and port are right (tcp://host:8786) and that no "
            "firewall blocks them, or empty Performance > Cluster to render here") from None
    folder = Path(tempfile.mkdtemp(prefix="lumina-upload-")) / WORKER_PACKAGE
    shutil.copytree(TRACER_DIR, folder, ignore=shutil.ignore_patterns("__pycache__"))
    try:
        client.register_plugin(UploadDirectory(str(folder), skip_words=("__pycache__",)))
    finally:
        shutil.rmtree(folder.parent, ignore_errors=True)
    return client


_CLIENTS = {}  # address -> Client, kept between renders (the upload is done once)


def cluster_client(address):
    """The session's client of the scheduler at `address`, connected on first use."""
    client = _CLIENTS.get(address)
    if client is None or client.status != "running":
        _CLIENTS[address] = client = connect(address)
    return client


def close_clients():
    for client in _CLIENTS.values():
        client.close()
    _CLIENTS.clear()
    _SCATTERED.clear()


_SCATTERED = {}  # id(client) -> (client, scene key, its future): F12 after F12 sends nothing


def scattered_scene(client, scene):
    """(future, key) of the packed scene on every worker of `client`, scattered once per
    scene content."""
    packed = pack(scene)
    key = packed.digest()
    known = _SCATTERED.get(id(client))
    if known is None or known[0] is not client or known[1] != key:
        future = client.scatter((packed.skeleton, packed.arrays, packed.package),
                                broadcast=True)
        _SCATTERED[id(client)] = known = (client, key, future)
    return known[2], key


class ClusterRenderer(BandRenderer):
    """Renders a SceneData on the workers of a distributed.Client; this process only
    schedules (no BVH) and accumulates what the tasks return."""

    def __init__(self, scene, client):
        start = time.perf_counter()
        mode, n = effective_mode(scene.settings)
        super().__init__(scene, tracing=build_tracing(scene, mode, n, plan_only=True))
        self.client = client
        self.remote = remote_module()
        self.scene_future, self.key = scattered_scene(client, scene)
        # The statistics are read from renderer.accel.stats (no cycle back to self).
        self.stats = RayStats()
        self.accel = SimpleNamespace(stats=self.stats)
        self.build_seconds = time.perf_counter() - start

    def trace_passes(self, on_band, should_stop):
        return self.run_passes(lambda items: self._pass(items, on_band, should_stop))

    def _task(self, items, number):
        item = items[number]
        detail = None if items is self.bands else (
            (item.band.x0, item.band.y0, item.band.x1, item.band.y1), item.pixels,
            item.lens, item.strata_depth)
        return self.client.submit(self.remote.trace_item, self.key, self.scene_future,
                                  number, detail, pure=False)

    def _pass(self, items, on_band, should_stop):
        from distributed import wait

        finished = self.finisher(items, on_band)
        futures = {self._task(items, n): n for n in range(len(items))}
        while futures:
            if should_stop is not None and should_stop():
                self.client.cancel(list(futures))
                self.cancelled = True
                return
            try:
                done, _ = wait(list(futures), timeout=POLL, return_when="FIRST_COMPLETED")
            except TimeoutError:
                continue
            for future in done:
                number = futures.pop(future)
                parts, rays = future.result()
                item = items[number]
                pixels = (self.film.band(item.y0, item.y1) if items is self.bands
                          else item.pixels)
                put_film_parts(self.film, pixels, parts, self.moving)
                for kind, count in rays.items():
                    self.stats.add(kind, count, 0.0)
                finished(number)
