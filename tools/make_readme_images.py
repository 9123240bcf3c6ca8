"""Render the images shown in the README into tools/readme/ (run from the repository root:
``python tools/make_readme_images.py``, or ``... shaders`` for the shader images only, ``... auto``
for the automatic-shading image only)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import rasterkern as rk
from rasterkern.output import save_image
from rasterkern.scenefile import default_scene_path
from rasterkern.shaders import light_direction, phong

OUT = Path(__file__).resolve().parent / "readme"

# ---- the two shaders of the README's "Writing a shader", verbatim
F0, F1, F2 = np.float32(0.0), np.float32(1.0), np.float32(2.0)


@rk.shader
def toon(n, p, v, lights, material, camera):
    """k = p0 flat diffuse bands (k >= 2), a hard-edged highlight, a black outline where N·V < 0.3."""
    nv = n[0] * v[0] + n[1] * v[1] + n[2] * v[2]
    if nv < np.float32(0.3):
        return F0, F0, F0                                    # the outline
    k = material[14]
    r, g, b = material[10], material[11], material[12]       # the ambient term ka·Ia·C
    for i in range(lights.shape[0]):
        lx, ly, lz, ok = light_direction(lights, i, p)       # unit L towards light i
        nl = max(n[0] * lx + n[1] * ly + n[2] * lz, F0)
        level = min(np.float32(math.floor(nl * k)), k - F1) / (k - F1)   # band j of k: j/(k-1)
        rv = F2 * nl * nv - (lx * v[0] + ly * v[1] + lz * v[2])         # R·V
        spec = material[2] if nl > F0 and rv > F0 and rv ** material[3] > np.float32(0.5) else F0
        r += lights[i, 4] * (material[1] * material[4] * level + spec * material[7])
        g += lights[i, 5] * (material[1] * material[5] * level + spec * material[8])
        b += lights[i, 6] * (material[1] * material[6] * level + spec * material[9])
    return r, g, b


@rk.shader
def rim(n, p, v, lights, material, camera):
    """The reflection model plus a rim light: (1 - N·V)^3 in the colour (p0, p1, p2)."""
    r, g, b = phong(n, p, v, lights, material, camera)
    t = F1 - max(n[0] * v[0] + n[1] * v[1] + n[2] * v[2], F0)
    t = t * t * t
    return r + t * material[14], g + t * material[15], b + t * material[16]


def _with_material(scene, index, **changes):
    """The scene with object ``index``'s material changed (the others keep theirs)."""
    objects = list(scene.objects)
    o = objects[index]
    objects[index] = rk.SceneObject(o.mesh, o.material.with_changes(**changes), o.shading, o.transform, o.name)
    return rk.Scene(objects=objects, lights=scene.lights, ambient=scene.ambient, camera=scene.camera,
                    background=scene.background)


def shader_images(scene) -> None:
    """toon.png: Spot in the default scene and a sphere with three bands; rim.png: Spot with the
    built-in model and with the rim light."""
    small = scene.camera.with_size(320, 240)
    spot_toon = _with_material(scene, 0, shader=toon, shader_params=(4,))
    a = rk.render(spot_toon, small)
    # the README's toon and the built-in shader="toon" compute the same colours
    b = rk.render(_with_material(scene, 0, shader="toon", shader_params=(4,)), small)
    assert np.allclose(a.color, b.color, atol=1e-5), float(np.abs(a.color - b.color).max())
    from rasterkern import primitives
    t = primitives.icosphere(subdivisions=5)
    sphere = rk.Mesh(t.vertices, t.faces, normals=t.normals)
    cam = rk.Camera(eye=(0.0, 0.0, 4.2), target=(0.0, 0.0, 0.0), fov_y=32.0, width=320, height=240,
                    near=1.0, far=10.0)
    ball = rk.render(rk.Scene(
        objects=[rk.SceneObject(sphere, rk.Material(ka=0.15, kd=0.7, ks=0.5, shininess=64.0,
                                                    color=(0.95, 0.55, 0.25), shader=toon,
                                                    shader_params=(3,)), "phong")],
        lights=[rk.DirectionalLight((-0.5, -0.5, -0.7071), 1.0)], ambient=1.0, camera=cam,
        background=scene.background))
    save_image(OUT / "toon.png", np.concatenate([a.color, ball.color], axis=1))
    plain = rk.render(scene, small)
    rimmed = rk.render(_with_material(scene, 0, shader=rim, shader_params=(0.5, 0.7, 1.4)), small)
    save_image(OUT / "rim.png", np.concatenate([plain.color, rimmed.color], axis=1))


def auto_images(scene) -> None:
    """auto_choice.png: the default scene with every object shading="auto", as rendered and
    with --show-choice (flat blue, Gouraud green, Phong red), and a glossy sphere of 5,120
    triangles with --show-choice."""
    small = scene.camera.with_size(320, 240)
    objects = [rk.SceneObject(o.mesh, o.material, "auto", o.transform, o.name) for o in scene.objects]
    auto_scene = rk.Scene(objects=objects, lights=scene.lights, ambient=scene.ambient,
                          camera=small, background=scene.background)
    shaded = rk.render(auto_scene)
    chosen = rk.render(auto_scene, show_choice=True)
    from rasterkern import primitives
    t = primitives.icosphere(subdivisions=4)
    sphere = rk.Mesh(t.vertices, t.faces, normals=t.normals)
    cam = rk.Camera(eye=(0.0, 0.0, 4.2), target=(0.0, 0.0, 0.0), fov_y=32.0, width=320, height=240,
                    near=1.0, far=10.0)
    ball = rk.render(rk.Scene(
        objects=[rk.SceneObject(sphere, rk.Material(ka=0.1, kd=0.6, ks=0.4, shininess=32.0,
                                                    color=(0.95, 0.55, 0.25)), "auto")],
        lights=[rk.PointLight((-3.0, 3.0, 4.0), 1.0)], ambient=1.0, camera=cam,
        background=scene.background), show_choice=True)
    save_image(OUT / "auto_choice.png", np.concatenate([shaded.color, chosen.color, ball.color], axis=1))


def main(argv=None) -> None:
    """All images, or with the argument ``shaders`` only toon.png and rim.png, with ``auto``
    only auto_choice.png."""
    import argparse
    parser = argparse.ArgumentParser(description=f"Render the README's images into tools/{OUT.name}/ "
                                                 "(overwriting those there).")
    parser.add_argument("only", nargs="?", choices=["shaders", "auto"],
                        help="only the shader images (toon.png, rim.png) or auto_choice.png")
    args = [a for a in [parser.parse_args(argv).only] if a]
    OUT.mkdir(exist_ok=True)
    scene = rk.load_scene(default_scene_path())
    if args == ["shaders"]:
        shader_images(scene)
        print(f"wrote {OUT / 'toon.png'}, {OUT / 'rim.png'}")
        return
    if args == ["auto"]:
        auto_images(scene)
        print(f"wrote {OUT / 'auto_choice.png'}")
        return
    rk.render(scene).save(OUT / "default.png")
    # the four algorithms side by side on the same scene
    small = scene.camera.with_size(320, 240)
    tiles = [rk.render(scene, small, shading=mode).color
             for mode in ("wireframe", "flat", "gouraud", "phong")]
    save_image(OUT / "modes.png", np.concatenate(tiles, axis=1))
    shader_images(scene)
    auto_images(scene)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
