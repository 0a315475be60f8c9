"""Reference comparison: render synth's exported scenes with Blender Cycles and compare.

Not part of synth or its CI. Run with Debian's Blender (3.4):

    synth generate --scene scenes/indoor.toml --n 12 --size 256x256 --out /tmp/ref/indoor
    synth generate --scene scenes/street.toml --n 12 --size 256x256 --out /tmp/ref/street
    blender -b --python tools/reference_render.py -- /tmp/ref/indoor /tmp/ref/street \
        --out /tmp/ref/out --samples 256

For every sample it runs `synth scene export`, imports the .glb, sets up the exact camera
(sensor fit, focal length and lens shift from K), the sun from KHR_lights_punctual, a uniform
world of the ambient term, Cycles with `--samples` samples and the Standard view transform,
renders, and reports SSIM (Gaussian window, sigma 1.5, on luma) and PSNR of synth's RGB against
the render, per sample and as the mean, as a Markdown table. `--sheet` writes side-by-side
images (synth left, Cycles right).
"""

import json
import math
import os
import subprocess
import sys

import numpy as np


def ssim(a, b):
    """Mean SSIM of two float images in [0, 1] (luma), Gaussian window sigma 1.5."""
    def blur(x):
        radius = 5
        k = np.exp(-0.5 * (np.arange(-radius, radius + 1) / 1.5) ** 2)
        k /= k.sum()
        x = np.apply_along_axis(lambda r: np.convolve(r, k, mode="same"), 0, x)
        return np.apply_along_axis(lambda r: np.convolve(r, k, mode="same"), 1, x)
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    mu_a, mu_b = blur(a), blur(b)
    va = blur(a * a) - mu_a ** 2
    vb = blur(b * b) - mu_b ** 2
    cov = blur(a * b) - mu_a * mu_b
    s = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / ((mu_a ** 2 + mu_b ** 2 + c1) * (va + vb + c2))
    return float(s[5:-5, 5:-5].mean())


def psnr(a, b):
    mse = float(((a - b) ** 2).mean())
    return float("inf") if mse == 0 else 10 * math.log10(1.0 / mse)


def luma(rgb):
    return rgb[..., 0] * 0.299 + rgb[..., 1] * 0.587 + rgb[..., 2] * 0.114


def render(glb, out_png, samples):
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=glb)
    with open(glb, "rb") as f:
        data = f.read()
    length = int.from_bytes(data[12:16], "little")
    doc = json.loads(data[20:20 + length])
    cam_extras = doc["nodes"][0]["extras"]
    width, height = cam_extras["width"], cam_extras["height"]
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.engine = "CYCLES"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = True
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    camera = next(o for o in scene.objects if o.type == "CAMERA")
    scene.camera = camera
    # The exact K: focal length in pixels over the sensor's larger side, shift for cx, cy.
    cam = camera.data
    cam.sensor_fit = "HORIZONTAL" if width >= height else "VERTICAL"
    cam.sensor_width = 32.0
    cam.sensor_height = 32.0
    side = max(width, height)
    cam.lens = cam_extras["f_px"] * 32.0 / side
    cam.shift_x = -cam_extras["shift_px"][0] / side
    cam.shift_y = cam_extras["shift_px"][1] / side
    cam.clip_start = 0.01
    cam.clip_end = 1000.0
    # synth's light: radiance L on a Lambertian albedo a gives a * L * cos / 1 in linear
    # units (no 1/pi); Blender's sun of strength S gives a * S * cos / pi, so S = pi * L.
    light = doc["extensions"]["KHR_lights_punctual"]["lights"][0]
    for o in scene.objects:
        if o.type == "LIGHT":
            o.data.energy = math.pi * light["intensity"]
            o.data.angle = 0.0
    ambient = doc["scenes"][0]["extras"]["ambient"]
    world = bpy.data.worlds.new("ambient")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs[0].default_value = (*ambient, 1.0)
    world.node_tree.nodes["Background"].inputs[1].default_value = 1.0
    scene.world = world
    scene.render.filepath = out_png
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    bpy.ops.render.render(write_still=True)


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    datasets, out, samples, synth_bin = [], "reference-out", 256, "synth"
    i = 0
    while i < len(argv):
        if argv[i] == "--out":
            out, i = argv[i + 1], i + 2
        elif argv[i] == "--samples":
            samples, i = int(argv[i + 1]), i + 2
        elif argv[i] == "--synth":
            synth_bin, i = argv[i + 1], i + 2
        else:
            datasets.append(argv[i])
            i += 1
    os.makedirs(out, exist_ok=True)
    from PIL import Image

    rows = []
    for dataset in datasets:
        name = os.path.basename(os.path.normpath(dataset))
        with open(os.path.join(dataset, "annotations.jsonl")) as f:
            images = [json.loads(line) for line in f]
        for image in images:
            stem = os.path.join(out, f"{name}-{image['image_id']:06d}")
            subprocess.run([synth_bin, "scene", "export", dataset, "--image",
                            str(image["image_id"]), "--out", stem + ".glb", "--overwrite",
                            "--quiet"], check=True)
            render(stem + ".glb", stem + "-cycles.png", samples)
            ours = np.asarray(Image.open(os.path.join(dataset, image["rgb"])).convert("RGB"),
                              dtype=np.float64) / 255.0
            ref = np.asarray(Image.open(stem + "-cycles.png").convert("RGB"),
                             dtype=np.float64) / 255.0
            s, p = ssim(luma(ours), luma(ref)), psnr(ours, ref)
            rows.append((name, image["image_id"], s, p))
            side = np.concatenate([ours, ref], axis=1)
            Image.fromarray((side * 255).round().astype(np.uint8)).save(stem + "-side.png")
            print(f"{name} {image['image_id']}: SSIM {s:.3f} PSNR {p:.2f} dB", flush=True)
    print("\n| scene | image | SSIM | PSNR dB |\n|---|---|---|---|")
    for name, image_id, s, p in rows:
        print(f"| {name} | {image_id} | {s:.3f} | {p:.2f} |")
    if rows:
        print(f"| **mean** | {len(rows)} | {np.mean([r[2] for r in rows]):.3f} | "
              f"{np.mean([r[3] for r in rows]):.2f} |")


if __name__ == "__main__":
    main()
