# SPDX-License-Identifier: GPL-3.0-or-later
"""The colour ramp and opacity curve, owned by a hidden node group so that they live in the .blend.

Python cannot own a ColorRamp or a CurveMapping; a ShaderNodeValToRGB and a ShaderNodeFloatCurve in a
node group that ``Scene.tetvol.tf_tree`` points to can (a PointerProperty to a node tree is saved
with the .blend, and the tree's nodes with it). This module
creates them, serialises them for presets, and turns them into tetvol's transfer function.
"""
import bpy

from .logic import transfer

TREE_NAME = ".TetVol Transfer Function"   # the leading dot hides it from most lists
RAMP_NODE = "Colour"
CURVE_NODE = "Opacity"


DEFAULT_COLOURS = ((0.5, 0.5, 0.5), (0.5, 0.5, 0.5))   # grey smoke: the new ramp's two stops; the curve is the diagonal


def default_transfer_function(settings):
    """What a new node group would give over [0, 1], for a scene whose group was never made (render()
    must not create ID data: it may run on the render thread)."""
    c0, c1 = DEFAULT_COLOURS
    return transfer.fit_transfer_function(
        lambda u: tuple(a + u * (b - a) for a, b in zip(c0, c1)), lambda u: u,
        transfer.RampDescription([0.0, 1.0], False, [0.0, 1.0]), 0.0, 1.0, settings.density)


def _ramp_node(owner, tree_property: str, tree_name: str, node_name: str, colours):
    """The ColorRamp node ``node_name`` in the node group ``owner.<tree_property>``, creating the group
    (named ``tree_name``) and the node (its two stops ``colours``) where missing (not in draw())."""
    tree = getattr(owner, tree_property)
    if tree is None:
        tree = bpy.data.node_groups.new(tree_name, "ShaderNodeTree")
        setattr(owner, tree_property, tree)
    node = tree.nodes.get(node_name)
    if node is None:
        node = tree.nodes.new("ShaderNodeValToRGB")
        node.name = node_name
        for element, colour in zip(node.color_ramp.elements, colours):
            element.color = (*colour, 1.0)
    return tree, node


def ensure_tree(settings):
    """The (ramp node, curve node) of ``settings``, creating the node group if needed (not in draw())."""
    tree, ramp = _ramp_node(settings, "tf_tree", TREE_NAME, RAMP_NODE, DEFAULT_COLOURS)
    curve = tree.nodes.get(CURVE_NODE)
    if curve is None:
        curve = tree.nodes.new("ShaderNodeFloatCurve")
        curve.name = CURVE_NODE
        curve.location = (0, -300)
    return ramp, curve


def nodes(settings):
    """(ramp node, curve node) or None when the tree does not exist yet (safe in draw())."""
    tree = settings.tf_tree
    if tree is None:
        return None
    ramp, curve = tree.nodes.get(RAMP_NODE), tree.nodes.get(CURVE_NODE)
    return None if ramp is None or curve is None else (ramp, curve)


def to_dict(settings) -> dict:
    """The ramp and curve as plain data (presets)."""
    ramp, curve = ensure_tree(settings)
    cr = ramp.color_ramp
    points = curve.mapping.curves[0].points
    return {"interpolation": cr.interpolation, "color_mode": cr.color_mode,
            "hue_interpolation": cr.hue_interpolation,
            "elements": [[e.position, list(e.color)] for e in cr.elements],
            "opacity": [[p.location[0], p.location[1], p.handle_type] for p in points]}


def from_dict(settings, data: dict) -> None:
    ramp, curve = ensure_tree(settings)
    cr = ramp.color_ramp
    cr.color_mode = data.get("color_mode", "RGB")
    cr.interpolation = data.get("interpolation", "LINEAR")
    cr.hue_interpolation = data.get("hue_interpolation", "NEAR")
    elements = data["elements"]
    while len(cr.elements) > 1:
        cr.elements.remove(cr.elements[-1])
    cr.elements[0].position, cr.elements[0].color = elements[0][0], elements[0][1]
    for position, color in elements[1:]:
        cr.elements.new(position).color = color
    points = curve.mapping.curves[0].points
    while len(points) > 2:
        points.remove(points[-1])
    opacity = data["opacity"]
    for i, (x, y, handle) in enumerate(opacity):
        point = points[i] if i < 2 else points.new(x, y)
        point.location = (x, y)
        point.handle_type = handle
    curve.mapping.update()


def state(settings) -> tuple:
    """Everything the transfer function depends on, hashable (ramp edits reach no depsgraph update)."""
    pair = nodes(settings)
    if pair is None:
        return ()
    ramp, curve = pair
    cr = ramp.color_ramp
    mapping = curve.mapping
    return (cr.interpolation, cr.color_mode, cr.hue_interpolation,
            tuple((e.position, tuple(e.color)) for e in cr.elements),
            tuple((tuple(p.location), p.handle_type) for p in mapping.curves[0].points),
            mapping.clip_min_x, mapping.clip_max_x, mapping.clip_min_y, mapping.clip_max_y, mapping.use_clip,
            mapping.extend)


_cache = {}


def unit_transfer_function(settings):
    """The tetvol transfer function of ``settings`` over the ramp's own positions [0, 1], fitted within
    ``logic.transfer.TOLERANCE`` (cached on the ramp, curve and density, so that a new data range
    refits nothing). Reads Blender data (the main or render thread); writes nothing but the curve's
    evaluation table."""
    pair = nodes(settings)
    if pair is None:
        return default_transfer_function(settings)
    ramp, curve = pair
    key = (state(settings), float(settings.density))
    hit = _cache.get(id(settings.id_data))
    if hit is not None and hit[0] == key:
        return hit[1]
    cr = ramp.color_ramp
    mapping = curve.mapping
    # evaluate() reads the curve's table, which Blender rebuilds from the points only on update(): a
    # script that moved points without it would otherwise fit the old curve (under the new points' key).
    mapping.update()
    curve0 = mapping.curves[0]
    description = transfer.RampDescription(
        stops=[e.position for e in cr.elements], constant=cr.interpolation == "CONSTANT",
        curve_points=[p.location[0] for p in curve0.points])
    tf = transfer.fit_transfer_function(lambda u: cr.evaluate(u)[:3], lambda u: mapping.evaluate(curve0, u),
                                        description, 0.0, 1.0, settings.density)
    _cache[id(settings.id_data)] = (key, tf)
    return tf


def transfer_function(settings, low: float, high: float):
    """The transfer function of ``settings`` over the data range [low, high]."""
    return transfer.to_range(unit_transfer_function(settings), low, high)


EMISSION_TREE_NAME = ".TetVol Emission Ramp"
EMISSION_RAMP_NODE = "Emission"


def ensure_emission_tree(volume_settings):
    """The emission colour ramp node of a Volume's settings, creating its node group if needed (an
    operator's job: not in draw()). A new ramp goes from black to a flame orange."""
    return _ramp_node(volume_settings, "emission_tree", EMISSION_TREE_NAME, EMISSION_RAMP_NODE,
                      ((0.0, 0.0, 0.0), (1.0, 0.45, 0.1)))[1]


def emission_ramp(volume_settings):
    tree = volume_settings.emission_tree
    return tree.nodes.get(EMISSION_RAMP_NODE) if tree is not None else None


def emission_state(volume_settings) -> tuple:
    """Everything a Volume's emission ramp holds, hashable (its edits reach no depsgraph update)."""
    node = emission_ramp(volume_settings)
    if node is None:
        return ()
    cr = node.color_ramp
    return (cr.interpolation, cr.color_mode, cr.hue_interpolation,
            tuple((e.position, tuple(e.color)) for e in cr.elements))


def unit_emission_points(volume_settings) -> tuple:
    """The emission ramp as (u, r, g, b) points over u in [0, 1], fitted within the transfer function's
    tolerance (main thread: it evaluates Blender's ramp); empty without a ramp."""
    node = emission_ramp(volume_settings)
    if node is None:
        return ()
    cr = node.color_ramp
    description = transfer.RampDescription(stops=[e.position for e in cr.elements],
                                           constant=cr.interpolation == "CONSTANT", curve_points=[])
    fitted = transfer.fit_transfer_function(lambda u: cr.evaluate(u)[:3], lambda u: 0.0, description, 0.0, 1.0, 1.0)
    return tuple(tuple(float(x) for x in row[:4]) for row in fitted.points)


def clear_cache():
    _cache.clear()
