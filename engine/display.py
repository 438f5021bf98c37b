"""Drawing the viewport's image with Blender's gpu module (the bpy side of
tracer/progressive.py).

The image (float RGBA, scene linear, rows bottom to top, what viewport.Snapshot holds) is
uploaded to a half-float GPUTexture once per new generation and drawn over the whole region,
stretched when the region was resized since it was traced. The caller binds Blender's
display-space shader around draw() (RenderEngine.bind_display_space_shader), as the
RenderEngine documentation's example and Cycles do, so the scene's view transform applies.

gpu is imported lazily: in background mode (F12 from a shell, the tests) Blender has no GPU
context until something asks for one, and this module must import there.
"""

import numpy as np


class ViewportDisplay:
    """The texture of the image on show."""

    def __init__(self):
        self.texture = None
        self.generation = None
        self.size = None
        self.uploads = 0

    def update(self, snapshot):
        """Upload a viewport.Snapshot's image unless it is the one already uploaded."""
        if snapshot is None or snapshot.generation == self.generation:
            return False
        import gpu

        width, height = snapshot.size
        pixels = np.ascontiguousarray(snapshot.image, np.float32).reshape(-1)
        buffer = gpu.types.Buffer("FLOAT", pixels.size, pixels)
        self.texture = gpu.types.GPUTexture((width, height), format="RGBA16F", data=buffer)
        self.generation, self.size = snapshot.generation, (width, height)
        self.uploads += 1
        return True

    def draw(self, width, height):
        """Draw the texture over (0, 0) - (width, height) in the current pixel space (the
        region's, in RenderEngine.view_draw), premultiplied alpha over what is below."""
        if self.texture is None:
            return False
        import gpu
        from gpu_extras.presets import draw_texture_2d

        gpu.state.blend_set("ALPHA_PREMULT")
        try:
            draw_texture_2d(self.texture, (0, 0), width, height)
        finally:
            gpu.state.blend_set("NONE")
        return True

    def free(self):
        self.texture = None
        self.generation = None
