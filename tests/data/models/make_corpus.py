#!/usr/bin/env python3
"""Writes the model-loader test corpus (see README.md). Run in this directory."""
import base64
import json
import struct


def write(path, data, mode="w"):
    with open(path, mode) as f:
        f.write(data)


# ---------- OBJ: bad ----------
write("bad/obj-index-out-of-range.obj", """# face 2 refers to vertex 5; only 4 exist
v 0 0 0
v 1 0 0
v 0 1 0
v 0 0 1
f 1 2 3
f 1 3 5
""")
write("bad/obj-nan-vertex.obj", """# vertex 3 is NaN
v 0 0 0
v 1 0 0
v nan 1 0
v 0 0 1
f 1 2 3
f 1 2 4
""")
write("bad/obj-inf-vertex.obj", """# vertex 4 is infinite
v 0 0 0
v 1 0 0
v 0 1 0
v 0 0 inf
f 1 2 3
f 1 2 4
""")
write("bad/obj-zero-area.obj", """# every triangle has zero area
v 0 0 0
v 1 0 0
v 2 0 0
v 0 1 0
f 1 2 3
f 4 4 1
""")
write("bad/obj-zero-extent.obj", """# a flat square: no extent along z
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
f 1 2 3 4
""")
write("bad/obj-no-faces.obj", """# vertices only
v 0 0 0
v 1 0 0
v 0 1 0
""")


# ---------- glTF helpers ----------
def tetra():
    pos = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
    idx = [0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3]
    return pos, idx


def gltf_doc(pos, idx):
    pb = b"".join(struct.pack("<3f", *p) for p in pos)
    ib = b"".join(struct.pack("<H", i) for i in idx)
    while len(ib) % 4:
        ib += b"\0"
    buf = pb + ib
    mn = [min(p[a] for p in pos) for a in range(3)]
    mx = [max(p[a] for p in pos) for a in range(3)]
    return {
        "asset": {"version": "2.0", "generator": "synth test corpus"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [{"byteLength": len(buf),
                     "uri": "data:application/octet-stream;base64," + base64.b64encode(buf).decode()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(pb), "target": 34962},
            {"buffer": 0, "byteOffset": len(pb), "byteLength": 2 * len(idx), "target": 34963}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(pos), "type": "VEC3", "min": mn, "max": mx},
            {"bufferView": 1, "componentType": 5123, "count": len(idx), "type": "SCALAR"}],
    }


def dump(path, doc):
    write(path, json.dumps(doc, indent=1) + "\n")


def requiring(extension):
    d = gltf_doc(pos, idx)
    d["extensionsUsed"] = [extension]
    d["extensionsRequired"] = [extension]
    return d


pos, idx = tetra()
d = gltf_doc(pos, idx)
d["nodes"] = [{"children": [1]}, {"children": [2], "mesh": 0}, {"children": [0]}]
dump("bad/gltf-node-cycle.gltf", d)
dump("bad/gltf-draco.gltf", requiring("KHR_draco_mesh_compression"))
dump("bad/gltf-mesh-quantization.gltf", requiring("KHR_mesh_quantization"))
dump("bad/gltf-meshopt.gltf", requiring("EXT_meshopt_compression"))

# glTF 1.0: dictionaries of objects, asset.version "1.0".
dump("bad/gltf-version-1.gltf", {
    "asset": {"version": "1.0"},
    "scene": "defaultScene",
    "scenes": {"defaultScene": {"nodes": ["node_1"]}},
    "nodes": {"node_1": {"meshes": ["mesh_1"]}},
    "meshes": {"mesh_1": {"primitives": [{"attributes": {"POSITION": "acc_pos"}, "indices": "acc_idx", "mode": 4}]}},
    "accessors": {}, "bufferViews": {}, "buffers": {},
})

d = gltf_doc(pos, idx)
d["images"] = [{"name": "nowhere", "mimeType": "image/png"}]
d["textures"] = [{"source": 0}]
d["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
d["meshes"][0]["primitives"][0]["material"] = 0
dump("bad/gltf-image-without-source.gltf", d)

dump("bad/gltf-index-out-of-range.gltf", gltf_doc(pos, [0, 2, 1, 0, 1, 7]))

d = gltf_doc([(0, 0, 0), (1, 0, 0), (float("nan"), 1, 0), (0, 0, 1)], idx)
d["accessors"][0]["min"] = [0, 0, 0]
d["accessors"][0]["max"] = [1, 1, 1]
dump("bad/gltf-nan-vertex.gltf", d)

d = gltf_doc(pos, idx)
d["accessors"][0]["count"] = 40
dump("bad/gltf-accessor-out-of-bounds.gltf", d)

d = gltf_doc(pos, idx)
d["bufferViews"][1]["byteLength"] = 4000
dump("bad/gltf-view-out-of-bounds.gltf", d)

write("bad/gltf-not-json.gltf", '{"asset": {"version": "2.0"}, "nodes": [\n')

# A GLB whose JSON chunk claims more bytes than the file has, then cut in half.
jb = json.dumps(gltf_doc(pos, idx)).encode()
while len(jb) % 4:
    jb += b" "
glb = b"glTF" + struct.pack("<II", 2, 12 + 8 + len(jb)) + struct.pack("<I", len(jb) + 1000) + b"JSON" + jb
write("bad/glb-truncated.glb", glb[: len(glb) // 2], "wb")

# ---------- tolerated ----------
cube_v = "\n".join(f"v {x} {y} {z}" for z in (0, 1) for y in (0, 1) for x in (0, 1))
cube_f = "\n".join("f " + " ".join(str(i + 1) for i in q) for q in
                   [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]])

write("tolerated/missing-mtl.obj", f"# its MTL library does not exist\nmtllib nowhere.mtl\nusemtl wood\n{cube_v}\n{cube_f}\n")
write("tolerated/missing-texture.mtl", "newmtl painted\nKd 0.8 0.2 0.1\nmap_Kd C:\\Users\\someone\\textures\\paint.jpg\n")
write("tolerated/missing-texture.obj", f"mtllib missing-texture.mtl\nusemtl painted\n{cube_v}\n{cube_f}\n")
write("tolerated/broken-texture.mtl", "newmtl glazed\nKd 0.1 0.6 0.3\nmap_Kd broken-texture.png\n")
write("tolerated/broken-texture.png", b"\x89PNG\r\n\x1a\n this is not a PNG", "wb")
write("tolerated/broken-texture.obj", f"mtllib broken-texture.mtl\nusemtl glazed\n{cube_v}\n{cube_f}\n")

# UTF-16LE with a BOM, material names with non-ASCII letters.
mtl16 = "newmtl matériau\nKd 0.3 0.4 0.5\n"
obj16 = f"# UTF-16LE with a byte-order mark\nmtllib utf16.mtl\nusemtl matériau\n{cube_v}\n{cube_f}\n"
write("tolerated/utf16.mtl", b"\xff\xfe" + mtl16.encode("utf-16-le"), "wb")
write("tolerated/utf16.obj", b"\xff\xfe" + obj16.encode("utf-16-le"), "wb")
# Latin-1 bytes (not UTF-8).
mtl1 = "newmtl Stoff_grün\nKd 0.2 0.5 0.2\n"
obj1 = f"# Latin-1: Stühle und Tische\nmtllib latin1.mtl\nusemtl Stoff_grün\n{cube_v}\n{cube_f}\n"
write("tolerated/latin1.mtl", mtl1.encode("latin-1"), "wb")
write("tolerated/latin1.obj", obj1.encode("latin-1"), "wb")

# Degenerate triangles among good ones, an n-gon, a point and a line.
write("tolerated/degenerate-and-ngon.obj", f"""# a cube whose +z face is a pentagon with a repeated corner; two zero-area triangles
{cube_v}
v 0.5 0 0
f 1 3 4 2
f 5 6 8 7 7
f 1 2 6 5
f 3 7 8 4
f 1 5 7 3
f 2 4 8 6
f 1 9 2
f 1 1 3
p 1
l 1 2
""")

# A non-triangle primitive beside a triangle one.
d = gltf_doc(pos, idx)
d["meshes"][0]["primitives"].append({"attributes": {"POSITION": 0}, "mode": 1})
dump("tolerated/gltf-lines-primitive.gltf", d)
# An external texture that does not exist.
d = gltf_doc(pos, idx)
d["images"] = [{"uri": "missing%20texture.png"}]
d["textures"] = [{"source": 0}]
d["materials"] = [{"name": "painted", "pbrMetallicRoughness": {
    "baseColorFactor": [0.2, 0.4, 0.6, 1.0], "baseColorTexture": {"index": 0}}}]
d["meshes"][0]["primitives"][0]["material"] = 0
dump("tolerated/gltf-missing-texture.gltf", d)
# POSITION without min/max (the specification requires them; some exporters leave them out).
d = gltf_doc(pos, idx)
del d["accessors"][0]["min"]
del d["accessors"][0]["max"]
dump("tolerated/gltf-no-position-bounds.gltf", d)

# A primitive whose POSITION names an accessor that does not exist.
d = gltf_doc(pos, idx)
d["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = 9
dump("bad/gltf-attribute-out-of-range.gltf", d)
