"""Render the images shown in the README into tools/readme/ (run from the repository root:
``python tools/make_readme_images.py``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import rasterkern as rk
from rasterkern.output import save_image
from rasterkern.scenefile import default_scene_path

OUT = Path(__file__).resolve().parent / "readme"


def main() -> None:
    OUT.mkdir(exist_ok=True)
    scene = rk.load_scene(default_scene_path())
    rk.render(scene).save(OUT / "default.png")
    # the four algorithms side by side on the same scene
    small = scene.camera.with_size(320, 240)
    tiles = [rk.render(scene, small, shading=mode).color
             for mode in ("wireframe", "flat", "gouraud", "phong")]
    save_image(OUT / "modes.png", np.concatenate(tiles, axis=1))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
