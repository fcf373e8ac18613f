"""The sky as a world node tree, from the same formulas as the numpy evaluator.

:func:`build_sky_group` builds a node group *Mie Sky* with inputs *Direction* (view ray,
world axes: x east, y north, z up) and *Sun Direction*, and output *Color* (sky radiance in
Blender RGB units, without the sun disc, which is a Sun lamp). Its body is
:func:`mie_core.runtime.evaluate.sky_radiance` evaluated with :class:`NodeOps`, so the formulas are
literally the ones the evaluator runs; only the texture filtering happens in Cycles' Image
Texture nodes (Linear, Extend, Non-Color), which :mod:`mie_core.lut.texture` reproduces.

The observer altitude is a constant of the group: the radius-dependent parts of the
parametrisation are then computed once in double precision instead of per sample in the
renderer's single precision (at r ≈ 6.4e6 m, r² − R0² in float32 would lose most digits
near the ground). The group is rebuilt when the altitude changes.
"""
from __future__ import annotations

from pathlib import Path

import bpy

from mie_core.lut.atlas import ATLAS, AtlasOps, ensure_atlas
from mie_core.lut.bundle import Bundle
from mie_core.runtime.evaluate import SkyModel, observer_radius, sky_radiance
from shader_nodes.node_math import Branch, NodeOps, Value

SKY_GROUP_PREFIX = "Mie Sky"
SUN_NODE = "Mie Sky Sun"
#: The AOV the world writes the sky radiance to (enable it with
#: :func:`shader_nodes.aerial.enable_aovs`), for compositing.
SKY_AOV = "mie_sky"
#: Resolution of Cycles' world importance map. Automatic picks 4096 × 2048 for a world without
#: the built-in sun disc, which costs 4–13 s per frame here; the sky is smooth (the sun is a
#: lamp), so a manual map this size samples it as well for well under a second.
IMPORTANCE_MAP_RESOLUTION = 512


def needs_atlas(engine: str) -> bool:
    """Whether a world for the render ``engine`` (``scene.render.engine``) must read its
    tables from one atlas image (:mod:`mie_core.lut.atlas`, lookups filtered by hand from
    unfiltered fetches): every EEVEE. Before Blender 4.5 EEVEE samples at most 4 images in
    a world (measured on 4.2.0: a fifth fails shader validation on overlapping samplers and
    the world renders black); from 4.5 on it samples more but mipmaps their lookups, which
    left the normal worlds 6–15 % off Cycles on Earth and the Mars sky view 3–6× too bright
    (single pixels 800×) on 5.0.1, against 0.03–0.04 % for the atlas worlds."""
    return engine.startswith("BLENDER_EEVEE")


def _ensure_oslquery() -> None:
    """Make Blender's bundled ``oslquery`` importable: a Script node gets no sockets without
    it, and the bpy module does not put Blender's own site-packages on ``sys.path``."""
    import sys

    try:
        import oslquery  # noqa: F401
        return
    except ImportError:
        pass
    version = f"{bpy.app.version[0]}.{bpy.app.version[1]}"
    for base in (Path(bpy.__file__).resolve().parents[3], Path(bpy.utils.resource_path("LOCAL"))):
        for site in base.glob(f"**/{version}/python/lib/python3*/site-packages") if base.name != version \
                else base.glob("python/lib/python3*/site-packages"):
            if (site / "oslquery").exists() and str(site) not in sys.path:
                sys.path.append(str(site))
                return


def _image(bundle: Bundle, name: str):
    """Load a bundle image as a Blender image that returns the stored floats exactly."""
    info = bundle.metadata["images"][name]
    return load_table_image(Path(bundle.path) / info["file"], f"MieSky {info['sha256'][:12]} {name}")


def load_table_image(path: Path, label: str, sha256: str | None = None):
    """Load a table (EXR) as a Blender image named ``label`` that returns the stored floats
    exactly (Non-Color, no alpha); an image of that name on another file is replaced, and
    one whose file was rewritten since (``sha256`` differs from the one it was loaded
    with) is reloaded."""
    img = bpy.data.images.get(label)
    if img is None or Path(bpy.path.abspath(img.filepath)).resolve() != Path(path).resolve():
        img = bpy.data.images.load(str(path), check_existing=False)
        img.name = label
    elif sha256 is not None and img.get("mie_sky_sha256") not in (None, sha256) \
            and not img.packed_file:
        img.reload()
    if sha256 is not None:
        img["mie_sky_sha256"] = sha256
    img.colorspace_settings.name = "Non-Color"
    img.alpha_mode = "NONE"
    return img


def ray_cosines(ops: NodeOps, view_socket, sun_socket, vectors: bool = False,
                unit_view: bool = False):
    """(μ, μ_s, ν) as node values from a view-direction and a sun-direction socket (world
    axes, z up; both normalised here): the cosines the run-time formulas take. With
    ``vectors``, (view, sun, μ, μ_s, ν), the first two the normalised vector sockets.
    ``unit_view`` trusts the view socket to be a unit vector already (the world's Generated
    coordinates are: measured |d| = 1 ± 1e-7) and saves a node per ray."""
    tree = ops.tree

    def normalised(socket, trusted=False):
        if not trusted:
            norm = ops.node("ShaderNodeVectorMath", operation="NORMALIZE")
            tree.links.new(socket, norm.inputs[0])
            socket = norm.outputs["Vector"]
        sep = ops.node("ShaderNodeSeparateXYZ")
        tree.links.new(socket, sep.inputs[0])
        return socket, Value(ops, sep.outputs["Z"])

    view, mu = normalised(view_socket, unit_view)
    sun, mu_s = normalised(sun_socket)
    dot = ops.node("ShaderNodeVectorMath", operation="DOT_PRODUCT")
    tree.links.new(view, dot.inputs[0])
    tree.links.new(sun, dot.inputs[1])
    nu = ops.clamp(Value(ops, dot.outputs["Value"]), -1.0, 1.0)
    return (view, sun, mu, mu_s, nu) if vectors else (mu, mu_s, nu)


def empty_sky_group(name: str, bundle: Bundle, altitude: float, ground: str):
    """The node group ``name``, created or emptied, with the sky groups' interface (inputs
    *Direction*, *Sun Direction*; output *Color*) and the properties the add-on reads back
    (``mie_sky_altitude``, ``mie_sky_ground``, ``mie_sky_bundle``)."""
    group = bpy.data.node_groups.get(name)
    if group is None:
        group = bpy.data.node_groups.new(name, "ShaderNodeTree")
    group.nodes.clear()
    group.interface.clear()
    group.interface.new_socket("Direction", in_out="INPUT", socket_type="NodeSocketVector")
    group.interface.new_socket("Sun Direction", in_out="INPUT", socket_type="NodeSocketVector")
    group.interface.new_socket("Color", in_out="OUTPUT", socket_type="NodeSocketColor")
    group["mie_sky_altitude"] = float(altitude)
    group["mie_sky_ground"] = ground
    group["mie_sky_bundle"] = str(bundle.path)
    return group


def atlas_image(folder: Path, tables: dict, sha256: dict):
    """The atlas of ``tables`` (:func:`mie_core.lut.atlas.ensure_atlas`: name → EXR path or
    a function giving the array; ``sha256``: name → hash) in ``folder``, loaded as a table
    image. Returns (image, layout)."""
    path, layout, sha = ensure_atlas(folder, tables, sha256)
    return load_table_image(path, f"MieSky {path.stem}", sha), layout


def build_sky_group(bundle: Bundle, altitude: float = 0.0, ground: str = "lit",
                    name: str | None = None, atlas: bool = False):
    """Build (or rebuild) the sky node group for ``bundle``, an observer ``altitude`` [m] and
    a ground mode (:data:`mie_core.runtime.evaluate.GROUND_MODES`). With ``atlas`` the
    tables are read from one atlas image (EEVEE, :func:`needs_atlas`).
    Returns the node group."""
    model = SkyModel.from_bundle(bundle)
    r = observer_radius(model.shape, altitude)
    group = empty_sky_group(name or f"{SKY_GROUP_PREFIX} ({bundle.metadata['preset']})",
                            bundle, altitude, ground)
    group["mie_sky_atlas"] = bool(atlas)
    if atlas:
        names = model.table_names()
        image, layout = atlas_image(
            Path(bundle.path), {n: (lambda n=n: bundle.image(n)) for n in names},
            {n: bundle.metadata["images"][n]["sha256"] for n in names})
        ops = AtlasOps(NodeOps(group, {ATLAS: image}), layout)
    else:
        ops = NodeOps(group, {n: _image(bundle, n) for n in model.table_names()})
    g_in = group.nodes.new("NodeGroupInput")
    g_in.location = (-600, 0)
    g_out = group.nodes.new("NodeGroupOutput")
    g_out.location = (1800, 0)

    mu, mu_s, nu = ray_cosines(ops, g_in.outputs["Direction"], g_in.outputs["Sun Direction"])

    color = sky_radiance(model, ops, r, mu, mu_s, nu, ground)
    group.interface.new_socket("Background", in_out="OUTPUT", socket_type="NodeSocketShader")
    background = ops.node("ShaderNodeBackground")
    if isinstance(color, Branch):
        # Sky rays and ground rays as two Background shaders in a Mix Shader: Cycles skips the
        # ground's extra lookups for every ray that sees the sky.
        ground_bg = ops.node("ShaderNodeBackground")
        mix = ops.node("ShaderNodeMixShader")
        ops._link(color.cond, mix.inputs["Fac"])
        group.links.new(color.if_false.socket, background.inputs["Color"])
        group.links.new(color.if_true.socket, ground_bg.inputs["Color"])
        group.links.new(background.outputs[0], mix.inputs[1])
        group.links.new(ground_bg.outputs[0], mix.inputs[2])
        group.links.new(mix.outputs[0], g_out.inputs["Background"])
        # The Color output (the AOV) is the sky branch: mixing in the ground's colour here
        # would make every ray evaluate the ground's nodes again.
        group.links.new(color.if_false.socket, g_out.inputs["Color"])
    else:
        group.links.new(color.socket, background.inputs["Color"])
        group.links.new(background.outputs[0], g_out.inputs["Background"])
        group.links.new(color.socket, g_out.inputs["Color"])
    return group


def group_name(bundle: Bundle, world, kind: str = "") -> str:
    """The name of a world's sky group: one group per world, so that rebuilding the sky of
    one world (another altitude or sun) never changes another world's."""
    return f"{SKY_GROUP_PREFIX}{kind} ({bundle.metadata['preset']}) · {world.name}"


def build_world(bundle: Bundle, world=None, altitude: float = 0.0, sun_direction=(0.0, 0.0, 1.0),
                ground: str = "lit", atlas: bool = False):
    """Build the world node tree: view direction → Mie Sky group → Background.

    The sun direction is a Combine XYZ node named ``"Mie Sky Sun"`` (see
    :func:`set_sun_direction`), so moving or keyframing the sun never rebuilds the tree.
    ``atlas``: read the tables from one atlas image (:func:`needs_atlas`). Returns the world.
    """
    world = world or bpy.data.worlds.new("Mie Sky")
    if bpy.app.version < (5, 0, 0):  # always on (and deprecated) from 5.0
        world.use_nodes = True
    world.node_tree.nodes.clear()
    group_node = world.node_tree.nodes.new("ShaderNodeGroup")
    group_node.node_tree = build_sky_group(bundle, altitude, ground, group_name(bundle, world),
                                           atlas)
    return wire_world(world, group_node, "Direction", "Sun Direction", sun_direction)


def wire_world(world, sky_node, direction_input: str, sun_input: str, sun_direction):
    """Complete a world tree around ``sky_node`` (already in it): Texture Coordinate
    (Generated: the view direction) and the sun's Combine XYZ node ``"Mie Sky Sun"`` → the
    sky node → its Background shader output (or a Background on its Color) → World Output; then set the sun and the fixed importance-map
    resolution; the sky also goes to the AOV ``mie_sky`` (for rays that hit the planet, the
    haze in front of it without the lit ground). Returns the world."""
    tree = world.node_tree
    coords = tree.nodes.new("ShaderNodeTexCoord")
    coords.location = (-600, 0)
    sun = tree.nodes.new("ShaderNodeCombineXYZ")
    sun.name = sun.label = SUN_NODE
    sun.location = (-600, -250)
    sky_node.location = (-300, 0)
    output = tree.nodes.new("ShaderNodeOutputWorld")
    output.location = (250, 0)
    tree.links.new(coords.outputs["Generated"], sky_node.inputs[direction_input])
    tree.links.new(sun.outputs[0], sky_node.inputs[sun_input])
    if "Background" in sky_node.outputs:  # the node group brings its own Background(s)
        tree.links.new(sky_node.outputs["Background"], output.inputs["Surface"])
    else:
        background = tree.nodes.new("ShaderNodeBackground")
        tree.links.new(sky_node.outputs["Color"], background.inputs["Color"])
        tree.links.new(background.outputs["Background"], output.inputs["Surface"])
    aov = tree.nodes.new("ShaderNodeOutputAOV")
    aov.aov_name = SKY_AOV
    aov.location = (250, -200)
    tree.links.new(sky_node.outputs["Color"], aov.inputs["Color"])
    set_sun_direction(world, sun_direction)
    world.cycles.sampling_method = "MANUAL"
    world.cycles.sample_map_resolution = IMPORTANCE_MAP_RESOLUTION
    return world


def set_sun_direction(world, direction) -> None:
    """Set the world's sun direction (unit vector, x east, y north, z up)."""
    node = world.node_tree.nodes[SUN_NODE]
    for i in range(3):
        node.inputs[i].default_value = float(direction[i])
