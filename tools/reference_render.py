"""Reference comparison: render synth's exported scenes with Blender Cycles and compare.

Not part of synth or its CI. Needs Debian's Blender (3.4) and, for Blender's Python,
`apt install python3-numpy python3-pil`. The run of docs/realism.md ("Reference comparison"):

    for s in 0 1; do
      synth generate --scene tools/reference/indoor.toml --n 8 --seed $s --out /tmp/ref/ds/indoor-s$s
      synth generate --scene tools/reference/street.toml --n 6 --seed $s --out /tmp/ref/ds/street-s$s
    done
    nice -n 10 blender -b -t 1 --python tools/reference_render.py -- \
        /tmp/ref/ds/indoor-s0 /tmp/ref/ds/indoor-s1 /tmp/ref/ds/street-s0 /tmp/ref/ds/street-s1 \
        --out /tmp/ref/main --samples 256

For every sample of every dataset it runs `synth scene export`, imports the .glb and sets up
Cycles to compute what synth's shading models (shaders/object.wgsl, shaders/brdf.wgsl):

- Camera: the exact K from the camera node's extras (focal length in pixels over the sensor's
  larger side, lens shift for the principal point).
- Sun: `KHR_lights_punctual`'s directional light, hard-edged (angle 0). synth's irradiance is
  pi times the light's radiance (a white Lambertian facing it renders at the radiance); a
  Blender sun of strength S gives irradiance S, so S = pi * radiance.
- Ambient: synth adds a uniform ambient radiance (the scene's `extras.ambient`) through the
  BRDF's directional albedo, with nothing occluding it; Cycles gets a uniform world of that
  radiance. The environment (room, street) neither casts shadows nor occludes light in synth,
  so here it is visible to camera rays only: the sun and the world reach through walls and
  ceilings as they do in synth, and no bounce light comes off them. Targets and distractors
  take part in full: they shadow the sun, occlude the world and light each other, which is
  what the comparison measures.
- BRDF: glTF's (and synth's) Lambert diffuse for dielectrics (`use_gltf_brdf`), not the
  Principled BSDF's Disney diffuse; `--bsdf principled` keeps the importer's material.
- Materials: datasets written before synth's export carried metallic and roughness (it wrote
  metallic 0 and roughness 1, and `models/` had neither), so for procedural models the script finds
  each part's class (wood, metal, fabric ...) from its base colour as synth does
  (src/procedural/materials.rs, `finish_of`) and uses the middle of the class's metallic and
  roughness ranges. synth draws the exact values and the procedural patterns (grain, weave,
  pebbling, brushing, speckle) from the model's seed; neither is reconstructed.
- Sky: synth's sky (a street's, or above a room without a ceiling) is a backdrop drawn where
  no geometry is, not part of the export; the render is made with a transparent film and
  composited over synth's own image in linear light, so the sky pixels are synth's.
- Pixels: a 1-pixel box filter (synth averages its 4x MSAA samples in the pixel), no dither,
  and Blender's Standard view transform (the sRGB curve, clipped), applied here to the linear
  render after compositing, quantised to 8 bits like synth's PNG.

It reports per sample SSIM (Gaussian window, sigma 1.5, on luma) over the whole image and over
the pixels Cycles covered (no sky), PSNR over RGB, and the mean signed luma difference
(synth minus Cycles) on the objects (synth's mask) and on the environment, then the means, as
a Markdown table, and the squared error's share by region (object interiors, silhouettes,
environment near the objects, the rest); `results.json` in `--out` holds every number. For each sample it writes `NAME-ID-cycles.png`, `NAME-ID-side.png` (synth left, Cycles
right) and `NAME-ID-diff.png` (synth, Cycles, |luma difference| x 4) into `--out`.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np
from PIL import Image

# Blender 3.4's glTF importer uses `np.bool`, which numpy 1.24 (Debian 12's) removed.
if "bool" not in vars(np):
    np.bool = bool

# --- Material classes of synth's procedural families (src/procedural/palette.rs and
# materials.rs): sRGB swatches and the (metallic, roughness) ranges of their finishes. ---

WOOD, PAINT, FABRIC, LEATHER = (0.0, (0.45, 0.75)), (0.0, (0.35, 0.6)), (0.0, (0.85, 1.0)), \
    (0.0, (0.4, 0.65))
METAL, PLASTIC, CAR_PAINT = (1.0, (0.2, 0.45)), (0.0, (0.3, 0.6)), (0.0, (0.15, 0.35))
GLASS, RUBBER = (0.0, (0.05, 0.12)), (0.0, (0.75, 0.95))

WOODS = [(0.72, 0.53, 0.34), (0.40, 0.26, 0.16), (0.82, 0.68, 0.47), (0.55, 0.30, 0.18),
         (0.87, 0.76, 0.60), (0.28, 0.19, 0.13), (0.92, 0.91, 0.88), (0.13, 0.13, 0.13)]
METALS = [(0.78, 0.78, 0.80), (0.60, 0.61, 0.63), (0.10, 0.10, 0.11), (0.72, 0.58, 0.32),
          (0.90, 0.90, 0.90)]
FABRICS = [(0.50, 0.50, 0.52), (0.26, 0.26, 0.28), (0.78, 0.70, 0.58), (0.16, 0.21, 0.38),
           (0.27, 0.42, 0.31), (0.58, 0.16, 0.13), (0.80, 0.60, 0.22), (0.16, 0.45, 0.48),
           (0.42, 0.25, 0.14), (0.93, 0.90, 0.82), (0.12, 0.11, 0.11), (0.55, 0.45, 0.60)]
BEDDING = [(0.95, 0.95, 0.94), (0.82, 0.83, 0.85), (0.70, 0.80, 0.90), (0.90, 0.85, 0.75),
           (0.85, 0.72, 0.74), (0.55, 0.62, 0.55), (0.30, 0.33, 0.42)]
CAR_PAINTS = [(0.93, 0.93, 0.93), (0.06, 0.06, 0.07), (0.70, 0.71, 0.73), (0.38, 0.39, 0.41),
              (0.65, 0.06, 0.06), (0.10, 0.25, 0.60), (0.07, 0.11, 0.25), (0.12, 0.32, 0.18),
              (0.92, 0.75, 0.10), (0.88, 0.40, 0.08), (0.35, 0.24, 0.16)]


def swatches():
    out = [(w, WOOD if i < 6 else PAINT) for i, w in enumerate(WOODS)]
    out += [(m, PAINT if i in (2, 4) else METAL) for i, m in enumerate(METALS)]
    out += [(f, LEATHER if i in (8, 10) else FABRIC) for i, f in enumerate(FABRICS)]
    out += [(b, FABRIC) for b in BEDDING] + [(c, CAR_PAINT) for c in CAR_PAINTS]
    out += [((0.93, 0.93, 0.90), FABRIC), ((0.12, 0.16, 0.20), GLASS),
            ((0.07, 0.07, 0.07), RUBBER), ((0.62, 0.63, 0.65), METAL),
            ((0.09, 0.09, 0.10), PLASTIC), ((0.90, 0.92, 0.95), GLASS),
            ((0.70, 0.05, 0.05), GLASS)]
    return out


def srgb_encode(linear):
    c = np.clip(linear, 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * np.power(c, 1 / 2.4) - 0.055)


def srgb_decode(srgb):
    return np.where(srgb <= 0.04045, srgb / 12.92, np.power((srgb + 0.055) / 1.055, 2.4))


def finish_of(linear_rgb):
    """(metallic, roughness) of a procedural part's linear base colour: the finish of the
    swatch it is a jittered copy of (one scale on all sRGB channels), else plastic; the
    middle of the finish's roughness range."""
    srgb = np.round(srgb_encode(np.asarray(linear_rgb, dtype=np.float64)) * 255) / 255
    best = None
    for swatch, finish in swatches():
        s = np.asarray(swatch)
        scale = float(s @ srgb / (s @ s))
        if abs(scale - 1.0) > 0.065:
            continue
        residual = float(((srgb - s * scale) ** 2).sum())
        if best is None or residual < best[0]:
            best = (residual, finish)
    metallic, roughness = best[1] if best and best[0] < 3 * 0.006 ** 2 else PLASTIC
    return metallic, 0.5 * (roughness[0] + roughness[1])


# --- Metrics. ---

def blur(x, sigma=1.5, radius=5):
    k = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    k /= k.sum()
    x = np.apply_along_axis(lambda r: np.convolve(r, k, mode="same"), 0, x)
    return np.apply_along_axis(lambda r: np.convolve(r, k, mode="same"), 1, x)


def ssim_map(a, b):
    """SSIM per pixel of two float images in [0, 1] (luma), Gaussian window sigma 1.5; the
    5-pixel border, where the window leaves the image, is cut off."""
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    mu_a, mu_b = blur(a), blur(b)
    va = blur(a * a) - mu_a ** 2
    vb = blur(b * b) - mu_b ** 2
    cov = blur(a * b) - mu_a * mu_b
    s = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / ((mu_a ** 2 + mu_b ** 2 + c1) * (va + vb + c2))
    return s[5:-5, 5:-5]


def psnr(a, b):
    mse = float(((a - b) ** 2).mean())
    return float("inf") if mse == 0 else 10 * math.log10(1.0 / mse)


def luma(rgb):
    return rgb[..., 0] * 0.299 + rgb[..., 1] * 0.587 + rgb[..., 2] * 0.114


# --- Rendering. ---

def glb_document(path):
    with open(path, "rb") as f:
        data = f.read()
    length = int.from_bytes(data[12:16], "little")
    return json.loads(data[20:20 + length])


def principled_of(material):
    if not material.use_nodes:
        return None
    return next((n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED"), None)


def use_gltf_brdf(material):
    """Gives a dielectric glTF 2.0's diffuse lobe, which is synth's (shaders/brdf.wgsl): Lambert
    on the base colour, less the 4 % the specular lobe takes at normal incidence. Blender 3.4's
    Principled BSDF has Disney's diffuse instead, whose retro-reflection brightens rough
    surfaces seen or lit at grazing angles (floors, ceilings, streets) by up to half again.
    The specular lobe stays the Principled BSDF's (GGX, Fresnel of IOR 1.5 on the microfacet
    normal, as synth's Schlick term): its base colour is set to black, which leaves no
    diffuse. Metals keep the Principled BSDF as it is (metallic 1 has no diffuse lobe)."""
    principled = principled_of(material)
    if principled is None or principled.inputs["Metallic"].default_value >= 0.5:
        return
    nodes, links = material.node_tree.nodes, material.node_tree.links
    output = next(n for n in nodes if n.type == "OUTPUT_MATERIAL")
    base = principled.inputs["Base Color"]
    diffuse = nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Roughness"].default_value = 0.0  # 0: Lambert, else Oren-Nayar
    weight = nodes.new("ShaderNodeMixRGB")
    weight.blend_type = "MULTIPLY"
    weight.inputs["Fac"].default_value = 1.0
    weight.inputs["Color2"].default_value = (0.96, 0.96, 0.96, 1.0)
    if base.is_linked:
        links.new(base.links[0].from_socket, weight.inputs["Color1"])
        links.remove(base.links[0])
    else:
        weight.inputs["Color1"].default_value = base.default_value
    links.new(weight.outputs["Color"], diffuse.inputs["Color"])
    base.default_value = (0.0, 0.0, 0.0, 1.0)
    principled.inputs["Specular"].default_value = 0.5  # F0 = 0.04
    both = nodes.new("ShaderNodeAddShader")
    links.new(diffuse.outputs[0], both.inputs[0])
    links.new(principled.outputs[0], both.inputs[1])
    links.new(both.outputs[0], output.inputs["Surface"])


def render(glb, out_exr, samples, bounces, classes=True, gltf_brdf=True):
    """Renders `glb` with Cycles to a linear, premultiplied RGBA EXR."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=glb)
    doc = glb_document(glb)
    cam_extras = doc["nodes"][0]["extras"]
    width, height = cam_extras["width"], cam_extras["height"]
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.use_denoising = False
    scene.cycles.seed = 0
    scene.cycles.max_bounces = bounces
    scene.cycles.diffuse_bounces = bounces
    scene.cycles.glossy_bounces = bounces
    scene.cycles.transmission_bounces = bounces
    scene.cycles.caustics_reflective = False
    scene.cycles.caustics_refractive = False
    scene.cycles.pixel_filter_type = "BOX"
    scene.cycles.filter_width = 1.0
    scene.render.film_transparent = True
    scene.render.dither_intensity = 0.0
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    camera = next(o for o in scene.objects if o.type == "CAMERA")
    scene.camera = camera
    # The exact K: focal length in pixels over the sensor's larger side, shift for cx, cy.
    cam = camera.data
    side = max(width, height)
    cam.sensor_fit = "HORIZONTAL" if width >= height else "VERTICAL"
    cam.sensor_width = cam.sensor_height = 32.0
    cam.lens = cam_extras["f_px"] * 32.0 / side
    cam.shift_x = -cam_extras["shift_px"][0] / side
    cam.shift_y = cam_extras["shift_px"][1] / side
    cam.clip_start = 0.01
    cam.clip_end = 1000.0
    light = doc["extensions"]["KHR_lights_punctual"]["lights"][0]
    for o in scene.objects:
        if o.type == "LIGHT":
            o.data.energy = math.pi * light["intensity"]
            o.data.color = light["color"]
            o.data.angle = 0.0
            o.data.cycles.cast_shadow = True
    ambient = doc["scenes"][0]["extras"]["ambient"]
    world = bpy.data.worlds.new("ambient")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs[0].default_value = (*ambient, 1.0)
    world.node_tree.nodes["Background"].inputs[1].default_value = 1.0
    scene.world = world
    reconstructed = 0
    for o in scene.objects:
        if o.type != "MESH":
            continue
        if "environment" in o.keys():
            # synth draws the room or street in a colour pass of its own: it casts no
            # shadows and the lights ignore it.
            o.visible_shadow = False
            o.visible_diffuse = False
            o.visible_glossy = False
            o.visible_transmission = False
            o.visible_volume_scatter = False
            continue
        model = o.get("model")
        if classes and model is not None and model.get("source") == "procedural":
            for slot in o.material_slots:
                bsdf = principled_of(slot.material)
                colour = tuple(bsdf.inputs["Base Color"].default_value)[:3]
                metallic, roughness = finish_of(colour)
                bsdf.inputs["Metallic"].default_value = metallic
                bsdf.inputs["Roughness"].default_value = roughness
                reconstructed += 1
    if gltf_brdf:
        for material in bpy.data.materials:
            use_gltf_brdf(material)
    scene.render.filepath = out_exr
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_mode = "RGBA"
    scene.render.image_settings.color_depth = "32"
    bpy.ops.render.render(write_still=True)
    return reconstructed


def read_exr_rgba(path):
    """Linear premultiplied RGBA of an EXR, top row first (through Blender's image loader)."""
    import bpy

    image = bpy.data.images.load(path)
    w, h = image.size
    pixels = np.empty(w * h * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    bpy.data.images.remove(image)
    return pixels.reshape(h, w, 4)[::-1].astype(np.float64)


def dilate(mask, radius):
    """`mask` grown by a disc of `radius` pixels (nothing wraps around the border)."""
    h, w = mask.shape
    padded = np.pad(mask, radius)
    out = np.zeros_like(mask)
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            if dx * dx + dy * dy <= radius * radius:
                out |= padded[radius + dy:radius + dy + h, radius + dx:radius + dx + w]
    return out


# The regions the squared error is split into: object interiors, silhouettes (within 1 px of
# the mask's edge, on either side), the environment within NEAR_PX of an object, the rest.
NEAR_PX = 12
REGIONS = ("interior", "silhouette", "near", "far")


def regions_of(objects):
    silhouette = dilate(objects, 1) & dilate(~objects, 1)
    grown = dilate(objects, NEAR_PX)
    return {"interior": objects & ~silhouette, "silhouette": silhouette,
            "near": grown & ~objects & ~silhouette, "far": ~grown}


def compare(dataset, image, exr, stem):
    ours8 = np.asarray(Image.open(os.path.join(dataset, image["rgb"])).convert("RGB"))
    ours = ours8.astype(np.float64) / 255.0
    mask = np.asarray(Image.open(os.path.join(dataset, image["mask"])))
    rgba = read_exr_rgba(exr)
    alpha = np.clip(rgba[..., 3:4], 0.0, 1.0)
    # The sky is synth's backdrop: composite the render over synth's image in linear light.
    linear = rgba[..., :3] + (1.0 - alpha) * srgb_decode(ours)
    ref8 = np.round(srgb_encode(linear) * 255).astype(np.uint8)
    ref = ref8.astype(np.float64) / 255.0
    Image.fromarray(ref8).save(stem + "-cycles.png")
    Image.fromarray(np.concatenate([ours8, ref8], axis=1)).save(stem + "-side.png")
    la, lb = luma(ours), luma(ref)
    # |synth - Cycles| on luma, times 4, as grey.
    error8 = np.round(np.clip(4 * np.abs(la - lb), 0, 1) * 255).astype(np.uint8)
    Image.fromarray(np.concatenate([ours8, ref8, np.repeat(error8[..., None], 3, axis=2)],
                                   axis=1)).save(stem + "-diff.png")
    smap = ssim_map(la, lb)
    covered = alpha[5:-5, 5:-5, 0] > 0.5
    objects = mask > 0
    environment = (~objects) & (alpha[..., 0] > 0.5)
    diff = la - lb
    squared = ((ours - ref) ** 2).sum(axis=2)
    total = max(float(squared.sum()), 1e-12)
    regions = {}
    for region, pixels in regions_of(objects).items():
        regions[region] = {
            "pixels": float(pixels.mean()),
            "error_share": float(squared[pixels].sum()) / total,
            "luma_bias": float(diff[pixels].mean()) if pixels.any() else float("nan"),
        }
    return {
        "regions": regions,
        "ssim": float(smap.mean()),
        "ssim_covered": float(smap[covered].mean()) if covered.any() else float("nan"),
        "psnr": psnr(ours, ref),
        "object_fraction": float(objects.mean()),
        "bias_objects": float(diff[objects].mean()) if objects.any() else float("nan"),
        "bias_environment": float(diff[environment].mean()) if environment.any()
        else float("nan"),
        "mae_objects": float(np.abs(diff[objects]).mean()) if objects.any() else float("nan"),
        "mae_environment": float(np.abs(diff[environment]).mean()) if environment.any()
        else float("nan"),
        "ssim_objects": float(smap[objects[5:-5, 5:-5]].mean()) if objects[5:-5, 5:-5].any()
        else float("nan"),
    }


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    p = argparse.ArgumentParser(prog="blender -b -t 1 --python tools/reference_render.py --")
    p.add_argument("datasets", nargs="+", help="dataset roots written by synth generate")
    p.add_argument("--out", default="reference-out", help="output folder")
    p.add_argument("--samples", type=int, default=128, help="Cycles samples per pixel")
    p.add_argument("--bounces", type=int, default=4, help="Cycles light bounces")
    p.add_argument("--materials", choices=["classes", "export"], default="classes",
                   help="classes: procedural parts get their class's metallic and roughness "
                   "(default); export: the .glb's materials as they are")
    p.add_argument("--bsdf", choices=["gltf", "principled"], default="gltf",
                   help="gltf: glTF's (and synth's) Lambert + GGX BRDF (default); principled: "
                   "Blender's Principled BSDF as the importer sets it up")
    p.add_argument("--synth", default="synth", help="the synth binary")
    p.add_argument("--limit", type=int, default=0, help="at most this many samples per dataset")
    p.add_argument("--reuse", action="store_true",
                   help="compare again with the renders (NAME-ID.exr) already in --out")
    return p.parse_args(argv)


def fmt(x, digits, sign=""):
    return "n/a" if x != x else f"{x:{sign}.{digits}f}"


def main():
    args = parse_args()
    os.makedirs(args.out, exist_ok=True)
    results = os.path.join(args.out, "results.json")
    previous = {}
    if args.reuse and os.path.exists(results):
        with open(results) as f:
            previous = {(r["dataset"], r["image_id"]): r for r in json.load(f)["rows"]}
    rows = []
    for dataset in args.datasets:
        name = os.path.basename(os.path.normpath(dataset))
        with open(os.path.join(dataset, "annotations.jsonl")) as f:
            images = [json.loads(line) for line in f]
        if args.limit:
            images = images[:args.limit]
        for image in images:
            stem = os.path.join(args.out, f"{name}-{image['image_id']:06d}")
            seconds, reconstructed = float("nan"), None
            if not (args.reuse and os.path.exists(stem + ".exr")):
                subprocess.run([args.synth, "scene", "export", dataset, "--image",
                                str(image["image_id"]), "--out", stem + ".glb", "--overwrite",
                                "--quiet"], check=True)
                start = time.monotonic()
                reconstructed = render(stem + ".glb", stem + ".exr", args.samples,
                                       args.bounces, args.materials == "classes",
                                       args.bsdf == "gltf")
                seconds = time.monotonic() - start
            row = {"dataset": name, "image_id": image["image_id"], "seconds": seconds,
                   "reconstructed_materials": reconstructed,
                   "objects": len(image["objects"]),
                   "distractors": len(image.get("distractors", [])),
                   "environment": (image.get("environment") or {}).get("kind", "none"),
                   **compare(dataset, image, stem + ".exr", stem)}
            rows.append(row)
            print(f"REF {name} {image['image_id']}: SSIM {row['ssim']:.3f} "
                  f"(covered {row['ssim_covered']:.3f}) PSNR {row['psnr']:.2f} dB, "
                  f"{seconds:.1f} s", flush=True)
            if reconstructed is None:
                # Reused: keep what the run that rendered measured.
                earlier = previous.get((name, image["image_id"]), {})
                for key in ("seconds", "reconstructed_materials"):
                    row[key] = earlier.get(key, row[key])
            with open(results + ".partial", "w") as f:
                json.dump({"samples": args.samples, "bounces": args.bounces,
                           "materials": args.materials, "bsdf": args.bsdf, "rows": rows},
                          f, indent=1)
            os.replace(results + ".partial", results)
    print("\n| scene | image | objects + distractors | SSIM | SSIM (no sky) | SSIM objects | "
          "PSNR dB | luma bias objects | luma bias environment |\n"
          "|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['dataset']} | {r['image_id']} | {r['objects']} + {r['distractors']} | "
              f"{r['ssim']:.3f} | {fmt(r['ssim_covered'], 3)} | {fmt(r['ssim_objects'], 3)} | "
              f"{r['psnr']:.2f} | {fmt(r['bias_objects'], 3, '+')} | "
              f"{fmt(r['bias_environment'], 3, '+')} |")
    if rows:
        def mean(key):
            return float(np.nanmean([r[key] for r in rows]))
        print(f"| **mean** | {len(rows)} | | **{mean('ssim'):.3f}** | {mean('ssim_covered'):.3f} | "
              f"{mean('ssim_objects'):.3f} | **{mean('psnr'):.2f}** | "
              f"{mean('bias_objects'):+.3f} | {mean('bias_environment'):+.3f} |")
        print("\n| region | share of pixels | share of squared error | luma bias |\n|---|---|---|---|")
        for region in REGIONS:
            def region_mean(key):
                return float(np.nanmean([r["regions"][region][key] for r in rows]))
            print(f"| {region} | {100 * region_mean('pixels'):.1f} % | "
                  f"{100 * region_mean('error_share'):.1f} % | {region_mean('luma_bias'):+.4f} |")


if __name__ == "__main__":
    main()
