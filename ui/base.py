"""What Lumina's panels share: the Properties editor, shown only under Lumina."""

ENGINE = "LUMINA"


class LuminaPanel:
    """A Properties-editor panel for Lumina. `context_attribute` (e.g. "material") hides it
    where the context has no such datablock."""

    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    COMPAT_ENGINES = {ENGINE}
    context_attribute = None

    @classmethod
    def poll(cls, context):
        if cls.context_attribute and getattr(context, cls.context_attribute, None) is None:
            return False
        return context.engine in cls.COMPAT_ENGINES



def split_layout(layout):
    """The layout with labels left of the fields, as Cycles' panels draw."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout
