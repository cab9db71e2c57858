"""Lays out the photographs that ship inside the scikit-image wheel as RGB PNGs, for the synthetic
generator's photo textures (`textures = "data/textures"`). The Motorcycle stereo pair, which the
main job evaluates on, is never among them; neither are the binary / synthetic test patterns."""
import pathlib
import sys

import numpy as np
import skimage
from PIL import Image

PHOTOS = ["astronaut.png", "brick.png", "camera.png", "cell.png", "chelsea.png", "clock_motion.png", "coffee.png",
          "coins.png", "color.png", "grass.png", "gravel.png", "hubble_deep_field.jpg", "ihc.png",
          "microaneurysms.png", "moon.png", "page.png", "retina.jpg", "rocket.jpg", "text.png"]

src = pathlib.Path(skimage.__file__).parent / "data"
out = pathlib.Path(sys.argv[1])
out.mkdir(parents=True, exist_ok=True)
for name in PHOTOS:
    img = np.asarray(Image.open(src / name).convert("RGB"))
    tmp = out / (pathlib.Path(name).stem + ".png.tmp")
    Image.fromarray(img).save(tmp, format="PNG")
    tmp.replace(out / (pathlib.Path(name).stem + ".png"))
print(f"textures {len(PHOTOS)} photos in {out}")
