"""Lumina's operators."""

import bpy

from ..engine.colour_management import set_exact_output


class LUMINA_OT_depth_exact_output(bpy.types.Operator):
    """Set the colour management and dither so that 8-bit files of the depth map hold
    exactly the encoded levels: View Transform Standard, Look None, Exposure 0, Gamma 1, no
    curves, Dither 0"""

    bl_idname = "lumina.depth_exact_output"
    bl_label = "Set Up Exact 8-bit Levels"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        set_exact_output(context.scene)
        self.report({"INFO"}, "Lumina: View Transform Standard, Look None, Exposure 0, "
                              "Gamma 1, no curves, Dither 0")
        return {"FINISHED"}


CLASSES = (LUMINA_OT_depth_exact_output,)
