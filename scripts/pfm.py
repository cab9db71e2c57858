"""Reading PFM files (as `smf infer --out d.pfm` and `smf export`'s check write them) into numpy."""
import numpy as np


def read_pfm_raster(path, dtype=np.float32):
    """A PFM file as an H x W x C array (C = 1 or 3; float32 unless `dtype`), top row first."""
    with open(path, "rb") as f:
        kind = f.readline().strip()
        if kind not in (b"Pf", b"PF"):
            raise ValueError(f"{path}: not a PFM file (header {kind!r})")
        w, h = (int(v) for v in f.readline().split())
        scale = float(f.readline().strip())
        channels = 3 if kind == b"PF" else 1
        data = np.frombuffer(f.read(w * h * channels * 4), dtype="<f4" if scale < 0 else ">f4")
    if data.size != w * h * channels:
        raise ValueError(f"{path}: expected {w}x{h}x{channels} floats, found {data.size}")
    return np.flipud(data.reshape(h, w, channels)).astype(dtype)


def read_pfm(path, dtype=np.float32):
    """The first channel of a PFM file as an H x W array (float32 unless `dtype`), top row first."""
    return read_pfm_raster(path, dtype)[..., 0]
