"""scene.lumina and the view layer -> Settings: the render settings and the passes asked for."""

from ..tracer.sampling import frame_seed
from ..tracer.scene import Settings


def export_settings(scene, view_layer=None):
    props = getattr(scene, "lumina", None)
    settings = Settings(film_transparent=bool(scene.render.film_transparent),
                        passes=requested_passes(view_layer))
    if props is not None:
        for name, kind in SETTINGS_FIELDS.items():
            setattr(settings, name, kind(getattr(props, name)))
    # Each frame of an animation gets its own jitter (Cycles' use_animated_seed, always on).
    settings.seed = frame_seed(settings.seed, scene.frame_current)
    return settings


def requested_passes(view_layer):
    """The optional passes the view layer asks for, in Settings.passes' names."""
    if view_layer is None:
        return frozenset()
    return frozenset({"NORMAL"} if view_layer.use_pass_normal else ())


# scene.lumina properties copied into Settings, with their types.
SETTINGS_FIELDS = {"max_depth": int, "shadows": bool, "threads": int, "seed": int,
                   "antialiasing": str, "samples": int, "light_samples": int,
                   "adaptive_threshold": float,
                   "fresnel": str, "min_throughput": float, "output": str,
                   "glass_shadows": str,
                   "depth_encoding": str, "depth_auto": bool, "depth_near": float,
                   "depth_far": float, "depth_invert": bool, "environment_sun": bool,
                   "motion_slices": int, "glossy_samples": int}
