"""The compositor node group: the rendered image out, data passes into EXR files (imports bpy).

Blender 5.0 runs the compositor as a node group assigned to ``scene.compositing_node_group``; in
background mode the Viewer node and ``Render Result`` pixels are empty, so every pass the dataset
needs (object index, mist, Cryptomatte) is written by File Output nodes and read back from disk
(:mod:`render.passes`).
"""

from __future__ import annotations

import os

import bpy

__all__ = ["add_compositor", "exr_output_node"]


def exr_output_node(ng, directory: str, color_mode: str):
    """A File Output node writing 32-bit ZIP EXR passes (``pass_*``) into ``directory``."""
    node = ng.nodes.new("CompositorNodeOutputFile")
    node.format.media_type = "IMAGE"  # bpy 5.0: before file_format
    node.format.file_format = "OPEN_EXR"
    node.format.color_mode = color_mode
    node.format.color_depth = "32"
    node.format.exr_codec = "ZIP"
    node.directory = directory + os.sep
    node.file_name = "pass_"
    return node


def add_compositor(scene, directory: str):
    """Compositor writing ``pass_index.exr``, ``pass_mist.exr`` and ``pass_crypto.exr`` per render."""
    ng = bpy.data.node_groups.new("vsaa_compositor", "CompositorNodeTree")
    ng.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
    rl = ng.nodes.new("CompositorNodeRLayers")
    out = ng.nodes.new("NodeGroupOutput")
    ng.links.new(rl.outputs["Image"], out.inputs[0])
    fo = exr_output_node(ng, directory, "BW")
    fo.file_output_items.new("FLOAT", "index")
    fo.file_output_items.new("FLOAT", "mist")
    ng.links.new(rl.outputs["Object Index"], fo.inputs["index"])
    ng.links.new(rl.outputs["Mist"], fo.inputs["mist"])
    fc = exr_output_node(ng, directory, "RGBA")
    fc.file_output_items.new("RGBA", "crypto")
    ng.links.new(rl.outputs["CryptoObject00"], fc.inputs["crypto"])
    scene.compositing_node_group = ng
    scene.render.use_compositing = True
    return ng
