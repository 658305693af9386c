# SPDX-License-Identifier: GPL-3.0-or-later
"""tetvol.blackbody against Blender's own Blackbody node, evaluated by Geometry Nodes on points whose
x coordinate is the temperature: 120 temperatures from 500 K to 20,000 K (beyond Blender's range at
both ends), every channel within 2e-3 of Blender's relative to the colour's largest channel (measured: 1.3e-3
at 800 K, the end of Blender's own fit, 4e-4 from 1000 K up)."""
import bpy
import numpy as np


def blender_blackbody(temperatures):
    tree = bpy.data.node_groups.new("Blackbody probe", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    position, separate = tree.nodes.new("GeometryNodeInputPosition"), tree.nodes.new("ShaderNodeSeparateXYZ")
    node = tree.nodes.new("ShaderNodeBlackbody")
    store = tree.nodes.new("GeometryNodeStoreNamedAttribute")
    store.data_type = "FLOAT_COLOR"
    store.inputs["Name"].default_value = "blackbody"
    tree.links.new(position.outputs[0], separate.inputs[0])
    tree.links.new(separate.outputs[0], node.inputs[0])
    tree.links.new(tree.nodes.new("NodeGroupInput").outputs[0], store.inputs["Geometry"])
    tree.links.new(node.outputs[0], store.inputs["Value"])
    tree.links.new(store.outputs[0], tree.nodes.new("NodeGroupOutput").inputs[0])
    mesh = bpy.data.meshes.new("temperatures")
    mesh.vertices.add(len(temperatures))
    co = np.zeros((len(temperatures), 3))
    co[:, 0] = temperatures
    mesh.vertices.foreach_set("co", co.ravel())
    obj = bpy.data.objects.new("temperatures", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.modifiers.new("probe", "NODES").node_group = tree
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    out = np.zeros(4 * len(temperatures))
    evaluated.data.attributes["blackbody"].data.foreach_get("color", out)
    return out.reshape(-1, 4)[:, :3]


def test_blackbody_matches_blenders_node(scene, tetvol):
    temperatures = np.geomspace(500.0, 20000.0, 120).astype(np.float32).astype(np.float64)
    want = blender_blackbody(temperatures)
    got = tetvol.blackbody(temperatures)
    error = np.abs(got - want).max(axis=1) / want.max(axis=1)
    assert error.max() < 2e-3, (temperatures[error.argmax()], got[error.argmax()], want[error.argmax()])
