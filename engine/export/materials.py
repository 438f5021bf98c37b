"""Blender materials to Blinn-Phong parameters (the mapping is documented in docs/materials.md).

Reads a material's node tree without importing bpy: only node and socket attributes are used,
so this module stays importable by the pure tracer tests.
"""

import math
import warnings

from ..tracer.glossy import GLOSSY_THRESHOLD

# Blender's surface for faces without a material: a grey diffuse of albedo 0.8.
DEFAULT_MATERIAL = {"name": "(no material)", "diffuse": (0.8, 0.8, 0.8),
                    "specular": (0.0, 0.0, 0.0), "shininess": 1.0, "ambient": 1.0,
                    "emission": (0.0, 0.0, 0.0), "mirror": (0.0, 0.0, 0.0),
                    "transmission": 0.0, "ior": 1.5,
                    "absorption_color": (1.0, 1.0, 1.0), "absorption_distance": 1.0,
                    "roughness": 0.0, "transmission_tint": (1.0, 1.0, 1.0),
                    "reflection_tint": (1.0, 1.0, 1.0), "alpha": 1.0}


def roughness_to_shininess(roughness):
    """Blinn-Phong exponent with the same highlight width as a microfacet lobe of roughness r:
    alpha = r^2 (Disney / Principled), s = 2 / alpha^2 - 2 (Walter et al. 2007, "Microfacet
    Models for Refraction through Rough Surfaces", eq. 30's Beckmann-Phong relation)."""
    alpha = max(roughness * roughness, 1e-2)
    return float(min(max(2.0 / (alpha * alpha) - 2.0, 1.0), 1e4))


def dielectric_f0(ior):
    """Normal-incidence Fresnel reflectance ((n - 1) / (n + 1))^2; 0 for an IOR that is not
    above 0 (reported by `checked`, not divided by)."""
    if not ior > 0.0:
        return 0.0
    return ((ior - 1.0) / (ior + 1.0)) ** 2


def uses_nodes(datablock):
    """use_nodes, which Blender 5.0 deprecates (always on there) and 4.x still honours."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return bool(getattr(datablock, "use_nodes", True))


def socket_value(node, name, default):
    """A node input's unlinked value; linked inputs (textures) fall back to that value too."""
    socket = node.inputs.get(name) if node is not None else None
    if socket is None or not hasattr(socket, "default_value"):
        return default
    value = socket.default_value
    try:
        return tuple(value)
    except TypeError:
        return float(value)


def rgb(value):
    return tuple(float(c) for c in tuple(value)[:3])


def output_shader(node_tree, socket="Surface"):
    """The node linked to the active material output's `socket` input, or None."""
    if node_tree is None:
        return None
    outputs = [n for n in node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]
    active = [n for n in outputs if getattr(n, "is_active_output", False)] or outputs
    if not active:
        return None
    surface = active[0].inputs.get(socket)
    if surface is None or not surface.is_linked:
        return None
    return surface.links[0].from_node


def surface_shader(node_tree):
    return output_shader(node_tree, "Surface")


def unit(value):
    """A weight clamped to [0, 1] as Cycles clamps the Principled BSDF's (saturatef); NaN
    stays NaN for `checked`."""
    return min(max(value, 0.0), 1.0) if math.isfinite(value) else value


def principled_parameters(node):
    """Principled v2 (Blender 4+) as Cycles weighs its closures (svm_node_closure_bsdf):
    metal takes Metallic m of the surface, the glass lobe (1 - m) t of what is left
    (t = Transmission Weight), the dielectric specular and diffuse layers (1 - m)(1 - t);
    the glass lobe's refraction is tinted by sqrt(Base Color) at each interface (in and out:
    Base Color), its reflection is not; Alpha weighs the whole surface."""
    base = rgb(socket_value(node, "Base Color", (0.8, 0.8, 0.8, 1.0)))
    metallic = unit(float(socket_value(node, "Metallic", 0.0)))
    roughness = float(socket_value(node, "Roughness", 0.5))
    ior = float(socket_value(node, "IOR", 1.5))
    level = float(socket_value(node, "Specular IOR Level", 0.5))
    tint = rgb(socket_value(node, "Specular Tint", (1.0, 1.0, 1.0, 1.0)))
    transmission = unit(float(socket_value(node, "Transmission Weight", 0.0)))
    emission = rgb(socket_value(node, "Emission Color", (0.0, 0.0, 0.0, 1.0)))
    strength = float(socket_value(node, "Emission Strength", 0.0))
    # Principled v2: F0 = ((ior-1)/(ior+1))^2 * 2 * specular_ior_level * tint for dielectrics,
    # the base colour for metals (Blender manual, Principled BSDF).
    f0 = dielectric_f0(ior) * 2.0 * level
    specular = tuple((1 - metallic) * f0 * t + metallic * b for t, b in zip(tint, base))
    diffuse_weight = (1.0 - metallic) * (1.0 - transmission)
    return {"diffuse": tuple(diffuse_weight * b for b in base), "specular": specular,
            "shininess": roughness_to_shininess(roughness),
            "emission": tuple(strength * e for e in emission),
            # Metals mirror their base colour (km = base x metallic); glass mirrors by Fresnel.
            "mirror": tuple(metallic * b for b in base),
            "transmission": (1.0 - metallic) * transmission, "ior": ior,
            "transmission_tint": tuple(math.sqrt(max(b, 0.0)) for b in base),
            "alpha": unit(float(socket_value(node, "Alpha", 1.0))),
            # The metallic and transmissive lobes' GGX roughness (tracer/glossy.py).
            "roughness": clamped_roughness(roughness)}


def glass_parameters(node):
    """Cycles' Glass BSDF: a dielectric of its IOR whose Color tints both the light
    refracted and the light reflected at each interface (reflection_tint =
    transmission_tint = max(Color, 0) in Cycles' svm_node_closure_bsdf)."""
    colour = tuple(max(c, 0.0) for c in rgb(socket_value(node, "Color", (1.0, 1.0, 1.0, 1.0))))
    return {"diffuse": (0.0, 0.0, 0.0), "specular": (0.0, 0.0, 0.0),
            "transmission": 1.0, "ior": float(socket_value(node, "IOR", 1.5)),
            "transmission_tint": colour, "reflection_tint": colour,
            "roughness": clamped_roughness(float(socket_value(node, "Roughness", 0.0)))}


def glossy_parameters(node):
    """Cycles' Glossy BSDF: a mirror of its colour (constant Fresnel, as Cycles' Glossy
    BSDF), with its roughness, and the Blinn-Phong highlight of that colour and width."""
    colour = rgb(socket_value(node, "Color", (0.8, 0.8, 0.8, 1.0)))
    roughness = float(socket_value(node, "Roughness", 0.5))
    return {"diffuse": (0.0, 0.0, 0.0), "specular": colour, "mirror": colour,
            "shininess": roughness_to_shininess(roughness),
            "roughness": clamped_roughness(roughness)}


def clamped_roughness(roughness):
    """Roughness in [0, 1], as Blender's sockets hold it; NaN stays NaN for `checked`."""
    return min(max(roughness, 0.0), 1.0) if math.isfinite(roughness) else roughness


# The Glossy BSDF's node (Blender 4.x named it Anisotropic, which 5.0 still uses).
GLOSSY_BSDFS = {"ShaderNodeBsdfGlossy", "ShaderNodeBsdfAnisotropic"}

# Node distributions whose lobe Lumina renders as single-scattering GGX instead, and the
# roughness from which that is reported: single scattering loses 1 % of the light at
# normal incidence at roughness 0.3, 8 % at 0.5 (docs/materials.md); below 0.3 the
# difference is under what the Cycles parity tests resolve.
MULTISCATTER_DISTRIBUTIONS = {"MULTI_GGX"}
MULTISCATTER_REPORTED_FROM = 0.3
ANISOTROPY_WARNING = ("Anisotropy is not modelled: rough metal and glass use an isotropic "
                      "GGX lobe of the same roughness")
# The anisotropy inputs of Principled (Anisotropic) and the Glossy BSDF (Anisotropy).
ANISOTROPY_SOCKETS = ("Anisotropic", "Anisotropy")
MULTISCATTER_WARNING = ("Multiscatter GGX is not modelled: rough metal and glass use "
                        "single-scattering GGX (slightly darker than Cycles' Multiscatter "
                        "GGX at high roughness)")


def volume_absorption(node_tree):
    """A Volume Absorption node on the Volume output, as Cycles reads it: absorption
    coefficient sigma = density x (1 - colour) per unit length (svm_node_closure_volume).
    The coefficient itself is handed on ("absorption"): the colour left after one unit,
    exp(-sigma), underflows for dense media (the glTF importer writes Density 1000 for thin
    glass); absorption_color / distance are what the panel shows."""
    node = output_shader(node_tree, "Volume")
    if node is None or node.bl_idname != "ShaderNodeVolumeAbsorption":
        return {}
    colour = rgb(socket_value(node, "Color", (0.8, 0.8, 0.8, 1.0)))
    density = float(socket_value(node, "Density", 1.0))
    sigma = tuple(max(density * (1.0 - c), 0.0) for c in colour)
    return {"absorption": sigma, "absorption_color": tuple(math.exp(-x) for x in sigma),
            "absorption_distance": 1.0}


# material.lumina fields used when its source is 'CUSTOM', and their SceneData names.
CUSTOM_FIELDS = {"diffuse_color": "diffuse", "specular_color": "specular",
                 "shininess": "shininess", "ambient": "ambient", "mirror_color": "mirror",
                 "transmission": "transmission", "ior": "ior",
                 "absorption_color": "absorption_color",
                 "absorption_distance": "absorption_distance", "roughness": "roughness",
                 "alpha": "alpha"}


def custom_parameters(settings):
    """Parameters from material.lumina (source 'CUSTOM')."""
    params = {}
    for prop, key in CUSTOM_FIELDS.items():
        value = getattr(settings, prop)
        params[key] = rgb(value) if hasattr(value, "__len__") else value
    params["transmission"] = 1.0 if params["transmission"] else 0.0
    if params["transmission"]:
        # Glass has no diffuse term in Lumina's model (as with Principled transmission):
        # ticking Glass makes the material glass, whatever Diffuse was left at.
        params["diffuse"] = (0.0, 0.0, 0.0)
    return params


def material_parameters(material):
    """Lumina's parameters of a Blender material (a bpy Material, or None): from
    material.lumina when its source is 'CUSTOM', else from the node tree."""
    if material is None:
        return dict(DEFAULT_MATERIAL)
    settings = getattr(material, "lumina", None)
    if settings is not None and settings.source == "CUSTOM":
        return checked(dict(DEFAULT_MATERIAL, name=material.name,
                            **custom_parameters(settings)), material)
    return checked(node_parameters(material), material)


def node_parameters(material):
    """Parameters derived from the material's nodes (docs/materials.md has the mapping)."""
    params = dict(DEFAULT_MATERIAL, name=material.name)
    tree = getattr(material, "node_tree", None)
    shader = surface_shader(tree) if uses_nodes(material) else None
    kind = shader.bl_idname if shader is not None else None
    if kind == "ShaderNodeBsdfPrincipled":
        params.update(principled_parameters(shader))
    elif kind == "ShaderNodeBsdfGlass":
        params.update(glass_parameters(shader))
    elif kind in GLOSSY_BSDFS:
        params.update(glossy_parameters(shader))
    elif kind == "ShaderNodeBsdfDiffuse":
        params["diffuse"] = rgb(socket_value(shader, "Color", (0.8, 0.8, 0.8, 1.0)))
    elif kind == "ShaderNodeEmission":
        colour = rgb(socket_value(shader, "Color", (1.0, 1.0, 1.0, 1.0)))
        strength = float(socket_value(shader, "Strength", 1.0))
        params.update(diffuse=(0.0, 0.0, 0.0), emission=tuple(strength * c for c in colour))
    else:
        # No node tree, or a shader Lumina does not model: the viewport display colour.
        params["diffuse"] = rgb(material.diffuse_color)
        params["specular"] = (material.specular_intensity * 0.08,) * 3
        params["shininess"] = roughness_to_shininess(material.roughness)
    if params["transmission"] and shader is not None:
        params.update(volume_absorption(tree))
    return params


def checked(params, material):
    """Raise ValueError with what to fix for values the tracer cannot use."""
    colours = (params["diffuse"] + params["specular"] + params["mirror"]
               + tuple(params.get("transmission_tint", ()))
               + tuple(params.get("reflection_tint", ()))
               + (params.get("alpha", 1.0), params.get("transmission", 0.0)))
    if not all(math.isfinite(c) for c in colours):
        raise ValueError(f"material '{material.name}' has a non-finite colour and renders "
                         "grey; set its colours to finite numbers")
    if not 0.0 <= params.get("roughness", 0.0) <= 1.0:
        raise ValueError(f"material '{material.name}' has roughness {params['roughness']:g} "
                         "and renders grey; set its Roughness between 0 and 1")
    if params["transmission"] and not params["ior"] > 0.0:
        raise ValueError(f"material '{material.name}' has IOR {params['ior']:g} and renders "
                         "grey; set its IOR above 0 (glass is 1.5)")
    return params


def read_material(material, report, frame=None, images=None):
    """A material's parameters, or the default material's with a warning when they cannot
    be read. A node tree the hand-read parameters do not cover (links into the shader, Mix
    / Add Shader) is compiled (engine/export/shader_graph.py): its constant rows replace
    the parameters, and "program" holds the ShaderProgram of the rows that vary per hit.
    `frame`: the scene frame image sequences are read at (None: the frame Blender holds);
    `images`: a list that gains the image of each Image Texture node compiled (the
    viewport's cache reads a material sampling a sequence again at another frame)."""
    try:
        params = checked(with_node_program(material, material_parameters(material), report,
                                           frame=frame, images=images), material)
    except ValueError as error:
        report.warn(str(error))
        return dict(DEFAULT_MATERIAL, name=material.name)
    shader = glossy_lobe_shader(material, params)
    if shader is not None:
        if (params["roughness"] >= MULTISCATTER_REPORTED_FROM
                and getattr(shader, "distribution", None) in MULTISCATTER_DISTRIBUTIONS):
            report.warn(MULTISCATTER_WARNING)
        if any(socket_value(shader, name, 0.0) != 0.0 for name in ANISOTROPY_SOCKETS):
            report.warn(ANISOTROPY_WARNING)
    return params


def with_node_program(material, params, report, textures=None, frame=None, images=None):
    """params updated from the compiled node tree (shader_graph.compile_material);
    textures(image_node, user) gives the Texture of an Image Texture node (default: the
    export's cache, images.TEXTURES, recording each node's image in `images`)."""
    from .images import TEXTURES
    from .shader_graph import compile_material
    settings = getattr(material, "lumina", None)
    if material is None or not uses_nodes(material) or (
            settings is not None and settings.source == "CUSTOM"):
        return params
    if textures is None:
        def textures(node, user):
            if images is not None:
                images.append(node.image)
            return TEXTURES.texture(node.image, node.image_user, report, user, frame)
    compiled = compile_material(material, report, textures)
    if compiled is None:
        return params
    program, constants = compiled
    params = dict(params, program=program)
    for name, value in constants.items():
        params[name] = value[0] if len(value) == 1 else value
    varying = program is not None and program.drives("transmission")
    if (params.get("transmission") or varying) and "absorption" not in params:
        params.update(volume_absorption(material.node_tree))
    return params


def glossy_lobe_shader(material, params):
    """The surface shader node of a material whose mirror or glass lobe Lumina traces as
    glossy (roughness above GLOSSY_THRESHOLD), to check what of it is not modelled (its
    distribution, anisotropy); None otherwise or for material.lumina's Custom source."""
    glossy = params["roughness"] > GLOSSY_THRESHOLD and (
        params["transmission"] or max(params["mirror"]) > 0.0)
    settings = getattr(material, "lumina", None)
    if not glossy or (settings is not None and settings.source == "CUSTOM"):
        return None
    tree = getattr(material, "node_tree", None)
    return surface_shader(tree) if uses_nodes(material) else None


def hidden_from_camera_by_shader(obj):
    """True for an object all of whose materials drive their BSDF's Alpha from a Light
    Path node: the trick that hides Blender's preview floor from camera rays in Cycles
    and EEVEE. Lumina reads only a constant Alpha, so previews leave such objects out."""
    materials = [slot.material for slot in getattr(obj, "material_slots", [])]
    return bool(materials) and all(alpha_from_light_path(m) for m in materials)


def alpha_from_light_path(material):
    tree = getattr(material, "node_tree", None) if material is not None else None
    if tree is None:
        return False
    has_light_path = any(n.bl_idname == "ShaderNodeLightPath" for n in tree.nodes)
    return has_light_path and any(
        n.bl_idname == "ShaderNodeBsdfPrincipled" and n.inputs.get("Alpha") is not None
        and n.inputs["Alpha"].is_linked for n in tree.nodes)
