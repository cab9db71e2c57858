//! Procedural stereo scenes for supervised pre-training when SceneFlow is absent: a background
//! surface and many occluders (rectangles, ellipses, thin bars) at different depths, fronto-parallel,
//! slanted or curved, rendered exactly into both views (so occlusions are real), with the exact
//! left disparity and the non-occlusion mask. Surfaces are painted with real photographs (a folder
//! given by `textures`, e.g. the scikit-image photos `cargo xtask data` lays out under
//! `data/textures/`) or, without one, with band-limited sinusoidal gratings. Each view gets its
//! own lighting (gain, bias) and sensor noise. Deterministic in (seed, index).
//!
//! Each surface has a left-view disparity `d(x, y) = d0 + gx·u + gy·v + kx·u² + ky·v²` with
//! `u = x − cx`, `v = y − cy`, and a texture painted in left coordinates; a right pixel `x_r`
//! sees the surface point `x_l` solving `x_l − d(x_l, y) = x_r` (from `x_r = x_l − d`), a quadratic
//! solved in closed form on its monotone branch (`∂d/∂x < 1` over each shape keeps it one-to-one).

use crate::rng::rng_for;
use crate::{Dataset, DisparityMap, Image, Plane, StereoSample};
use rand::Rng;
use rand_distr::{Distribution, Normal};
use smf_core::{Error, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Generator settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SyntheticConfig {
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Smallest disparity (px, the far background).
    pub min_disparity: f32,
    /// Largest disparity (px, the nearest object).
    pub max_disparity: f32,
    /// Foreground objects per scene (each scene draws between half of this and this many).
    pub objects: usize,
    /// Probability that an object is slanted rather than fronto-parallel.
    pub slanted_fraction: f32,
    /// Probability that a slanted surface is also curved (quadratic disparity).
    pub curved_fraction: f32,
    /// Thin bars (1–4 px wide: poles, wires, chair legs) per scene, on top of `objects`.
    pub thin_structures: usize,
    /// A folder of photographs (PNG / JPEG) to paint the surfaces with; `None` paints gratings.
    pub textures: Option<PathBuf>,
    /// Per-view lighting change: gains in `1 ± lighting`, biases in `±lighting / 4`.
    pub lighting: f32,
    /// Largest per-view Gaussian noise σ (each view draws σ in `0..noise`), in 0..1 intensity.
    pub noise: f32,
    /// Seed of the whole dataset.
    pub seed: u64,
    /// Number of scenes.
    pub length: usize,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        Self {
            width: 512,
            height: 256,
            min_disparity: 2.0,
            max_disparity: 64.0,
            objects: 6,
            slanted_fraction: 0.5,
            curved_fraction: 0.0,
            thin_structures: 0,
            textures: None,
            lighting: 0.0,
            noise: 0.0,
            seed: 0,
            length: 1000,
        }
    }
}

impl SyntheticConfig {
    /// One realistic test scene of `width × height` with disparities up to `max_disparity`: 10
    /// objects and 3 thin bars, slanted and curved surfaces, per-view lighting and noise, painted
    /// with the photographs of `textures` (gratings without); scene `seed`.
    pub fn test_scene(width: usize, height: usize, max_disparity: f32, textures: Option<PathBuf>, seed: u64) -> Self {
        Self {
            width,
            height,
            min_disparity: (max_disparity / 100.0).max(0.5),
            max_disparity,
            objects: 10,
            slanted_fraction: 0.6,
            curved_fraction: 0.3,
            thin_structures: 3,
            textures,
            lighting: 0.1,
            noise: 0.01,
            seed,
            length: 1,
        }
    }

    fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(Error::invalid("synthetic config", m));
        if self.width < 8 || self.height < 8 {
            return bad("width and height must be at least 8");
        }
        if !(self.min_disparity >= 0.0 && self.max_disparity > self.min_disparity) {
            return bad("need 0 <= min_disparity < max_disparity");
        }
        if self.max_disparity >= self.width as f32 {
            return bad("max_disparity must be below the width");
        }
        for (name, v) in [("slanted_fraction", self.slanted_fraction), ("curved_fraction", self.curved_fraction)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(Error::invalid("synthetic config", format!("{name} must be in 0..1, got {v}")));
            }
        }
        if !(0.0..=0.5).contains(&self.lighting) || !(0.0..=0.2).contains(&self.noise) {
            return bad("lighting must be in 0..0.5 and noise in 0..0.2");
        }
        Ok(())
    }
}

/// A surface's outline in left-view coordinates.
#[derive(Debug, Clone, Copy)]
enum Shape {
    Everywhere,
    Rect { x0: f32, y0: f32, x1: f32, y1: f32 },
    Ellipse { cx: f32, cy: f32, rx: f32, ry: f32 },
    /// A thin rotated bar: centre, unit direction, half length, half width.
    Bar { cx: f32, cy: f32, dx: f32, dy: f32, half_len: f32, half_width: f32 },
}

impl Shape {
    fn contains(&self, x: f32, y: f32) -> bool {
        match *self {
            Shape::Everywhere => true,
            Shape::Rect { x0, y0, x1, y1 } => x >= x0 && x <= x1 && y >= y0 && y <= y1,
            Shape::Ellipse { cx, cy, rx, ry } => ((x - cx) / rx).powi(2) + ((y - cy) / ry).powi(2) <= 1.0,
            Shape::Bar { cx, cy, dx, dy, half_len, half_width } => {
                let (u, v) = (x - cx, y - cy);
                (u * dx + v * dy).abs() <= half_len && (v * dx - u * dy).abs() <= half_width
            }
        }
    }

    /// The shape's bounding box `(x0, y0, x1, y1)`.
    fn bounds(&self, w: f32, h: f32) -> (f32, f32, f32, f32) {
        let (x0, y0, x1, y1) = match *self {
            Shape::Everywhere => (0.0, 0.0, w, h),
            Shape::Rect { x0, y0, x1, y1 } => (x0, y0, x1, y1),
            Shape::Ellipse { cx, cy, rx, ry } => (cx - rx, cy - ry, cx + rx, cy + ry),
            Shape::Bar { cx, cy, dx, dy, half_len, half_width } => {
                let (ex, ey) = (dx.abs() * half_len + dy.abs() * half_width, dy.abs() * half_len + dx.abs() * half_width);
                (cx - ex, cy - ey, cx + ex, cy + ey)
            }
        };
        (x0, y0, x1, y1)
    }
}

/// One sinusoidal grating of a texture.
#[derive(Debug, Clone, Copy)]
struct Wave {
    kx: f32,
    ky: f32,
    phase: f32,
    amplitude: [f32; 3],
}

/// How a surface is painted (in its own left-view coordinates).
#[derive(Debug, Clone)]
enum Paint {
    Grating { base: [f32; 3], waves: Vec<Wave> },
    /// A photo, rotated by (cos, sin), magnified `scale` times, shifted to (ox, oy) in photo
    /// pixels, with a colour gain per channel.
    Photo { index: usize, cos: f32, sin: f32, scale: f32, ox: f32, oy: f32, gain: [f32; 3] },
}

#[derive(Debug, Clone)]
struct Surface {
    shape: Shape,
    d0: f32,
    gx: f32,
    gy: f32,
    kx: f32,
    ky: f32,
    cx: f32,
    cy: f32,
    paint: Paint,
}

/// Bilinear sample of `img` at (u, v) with mirrored borders.
fn sample(img: &Image, u: f32, v: f32, out: &mut [f32]) {
    let mirror = |t: f32, n: usize| {
        let period = 2.0 * (n as f32 - 1.0);
        let t = t.rem_euclid(period);
        if t > n as f32 - 1.0 {
            period - t
        } else {
            t
        }
    };
    let (u, v) = (mirror(u, img.width), mirror(v, img.height));
    let (x0, y0) = (u.floor() as usize, v.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(img.width - 1), (y0 + 1).min(img.height - 1));
    let (fx, fy) = (u - x0 as f32, v - y0 as f32);
    for (c, o) in out.iter_mut().enumerate() {
        let p = |x: usize, y: usize| img.data[(y * img.width + x) * 3 + c];
        let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
        let bottom = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
        *o = top * (1.0 - fy) + bottom * fy;
    }
}

impl Surface {
    fn disparity(&self, x: f32, y: f32) -> f32 {
        let (u, v) = (x - self.cx, y - self.cy);
        self.d0 + self.gx * u + self.gy * v + self.kx * u * u + self.ky * v * v
    }

    /// The left-view x of the surface point seen at right-view `xr`, solving `x − d(x, y) = xr` in
    /// closed form: with `u = x − cx`, `kx·u² + (gx − 1)·u + c = 0`, `c = d0 + gy·v + ky·v² + xr − cx`;
    /// the root on the branch where `x − d(x)` increases (`1 − ∂d/∂x = √D ≥ 0`), written so that it
    /// is stable for `kx → 0` (planes: `u = c / (1 − gx)`). NaN when no point of the row maps there.
    fn left_x(&self, xr: f32, y: f32) -> f32 {
        let v = y - self.cy;
        let c = self.d0 + self.gy * v + self.ky * v * v + xr - self.cx;
        let b = 1.0 - self.gx;
        let disc = b * b - 4.0 * self.kx * c;
        if disc < 0.0 {
            return f32::NAN;
        }
        self.cx + 2.0 * c / (b + disc.sqrt())
    }

    fn colour(&self, photos: &[Image], x: f32, y: f32, out: &mut [f32]) {
        match &self.paint {
            Paint::Grating { base, waves } => {
                out.copy_from_slice(base);
                for w in waves {
                    let s = (w.kx * x + w.ky * y + w.phase).sin();
                    for (o, a) in out.iter_mut().zip(&w.amplitude) {
                        *o += a * s;
                    }
                }
            }
            Paint::Photo { index, cos, sin, scale, ox, oy, gain } => {
                let (u, v) = (x - self.cx, y - self.cy);
                sample(&photos[*index], (cos * u - sin * v) / scale + ox, (sin * u + cos * v) / scale + oy, out);
                out.iter_mut().zip(gain).for_each(|(o, g)| *o *= g);
            }
        }
        out.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
    }
}

fn grating(rng: &mut impl Rng) -> Paint {
    let base = [rng.gen_range(0.2..0.8), rng.gen_range(0.2..0.8), rng.gen_range(0.2..0.8)];
    let waves = (0..6)
        .map(|_| {
            // wavelengths of 10..60 px keep bilinear interpolation error small
            let k = std::f32::consts::TAU / rng.gen_range(10.0..60.0f32);
            let theta = rng.gen_range(0.0..std::f32::consts::PI);
            let a = rng.gen_range(0.03..0.1);
            Wave { kx: k * theta.cos(), ky: k * theta.sin(), phase: rng.gen_range(0.0..std::f32::consts::TAU), amplitude: [a * rng.gen_range(0.5..1.5), a * rng.gen_range(0.5..1.5), a * rng.gen_range(0.5..1.5)] }
        })
        .collect();
    Paint::Grating { base, waves }
}

fn paint(rng: &mut impl Rng, photos: &[Image]) -> Paint {
    if photos.is_empty() {
        return grating(rng);
    }
    let index = rng.gen_range(0..photos.len());
    let theta = rng.gen_range(0.0..std::f32::consts::TAU);
    let p = &photos[index];
    let tint = rng.gen_range(0.7..1.2f32);
    Paint::Photo {
        index,
        cos: theta.cos(),
        sin: theta.sin(),
        // magnified 1.3–3×: with the load-time blur the texture is band-limited as a camera image is,
        // so resampling it at the right view's sub-pixel positions stays close to exact
        scale: rng.gen_range(1.3..3.0),
        ox: rng.gen_range(0.0..p.width as f32),
        oy: rng.gen_range(0.0..p.height as f32),
        gain: [tint * rng.gen_range(0.85..1.15), tint * rng.gen_range(0.85..1.15), tint * rng.gen_range(0.85..1.15)],
    }
}

/// Where the disparity of a quadratic surface can be extreme over the box `b`: its corners, edge
/// midpoints and centre, and the parabola's vertex `u = −g / (2k)` along each axis, clamped to it.
fn probes(s: &Surface, (x0, y0, x1, y1): (f32, f32, f32, f32)) -> Vec<(f32, f32)> {
    let vertex = |g: f32, k: f32, c: f32, lo: f32, hi: f32| if k != 0.0 { (c - g / (2.0 * k)).clamp(lo, hi) } else { (lo + hi) / 2.0 };
    let xs = [x0, (x0 + x1) / 2.0, x1, vertex(s.gx, s.kx, s.cx, x0, x1)];
    let ys = [y0, (y0 + y1) / 2.0, y1, vertex(s.gy, s.ky, s.cy, y0, y1)];
    xs.iter().flat_map(|&x| ys.map(move |y| (x, y))).collect()
}

/// Scale slopes and curvature down until the disparity stays in `[lo, hi]` over the box.
fn fit_slopes(s: &mut Surface, bounds: (f32, f32, f32, f32), lo: f32, hi: f32) {
    for _ in 0..20 {
        if probes(s, bounds).iter().all(|(x, y)| (lo..=hi).contains(&s.disparity(*x, *y))) {
            return;
        }
        s.gx *= 0.5;
        s.gy *= 0.5;
        s.kx *= 0.5;
        s.ky *= 0.5;
    }
    (s.gx, s.gy, s.kx, s.ky) = (0.0, 0.0, 0.0, 0.0);
}

/// Slopes and curvatures of a tilted surface of extent `(ew, eh)`: |∂d/∂x| ≤ 0.15 + 0.2 at its edge.
fn tilt(rng: &mut impl Rng, cfg: &SyntheticConfig, ew: f32, eh: f32) -> (f32, f32, f32, f32) {
    if !rng.gen_bool(cfg.slanted_fraction as f64) {
        return (0.0, 0.0, 0.0, 0.0);
    }
    let (gx, gy) = (rng.gen_range(-0.15..0.15), rng.gen_range(-0.15..0.15));
    if !rng.gen_bool(cfg.curved_fraction as f64) {
        return (gx, gy, 0.0, 0.0);
    }
    // 2·k·(extent/2) ≤ 0.2 bounds the curvature's share of the slope
    (gx, gy, rng.gen_range(-0.2..0.2) / ew.max(1.0), rng.gen_range(-0.2..0.2) / eh.max(1.0))
}

fn object(rng: &mut impl Rng, cfg: &SyntheticConfig, photos: &[Image], lo: f32, d0: f32, thin: bool) -> Surface {
    let (w, h) = (cfg.width as f32, cfg.height as f32);
    let (cx, cy) = (rng.gen_range(0.0..w), rng.gen_range(0.0..h));
    let (shape, ew, eh) = if thin {
        let a = rng.gen_range(0.0..std::f32::consts::PI);
        let half_len = rng.gen_range(0.15..0.6) * w.max(h);
        let shape = Shape::Bar { cx, cy, dx: a.cos(), dy: a.sin(), half_len, half_width: rng.gen_range(0.5..2.0) };
        (shape, 2.0 * half_len * a.cos().abs(), 2.0 * half_len * a.sin().abs())
    } else {
        let (ow, oh) = (w * rng.gen_range(0.08..0.4), h * rng.gen_range(0.1..0.45));
        let shape = if rng.gen_bool(0.5) {
            Shape::Rect { x0: cx - ow / 2.0, y0: cy - oh / 2.0, x1: cx + ow / 2.0, y1: cy + oh / 2.0 }
        } else {
            Shape::Ellipse { cx, cy, rx: ow / 2.0, ry: oh / 2.0 }
        };
        (shape, ow, oh)
    };
    let (gx, gy, kx, ky) = tilt(rng, cfg, ew, eh);
    // bars are slanted at most: a curvature sized by a bar's length folds across its width
    let (kx, ky) = if thin { (0.0, 0.0) } else { (kx, ky) };
    let mut s = Surface { shape, d0, gx, gy, kx, ky, cx, cy, paint: paint(rng, photos) };
    fit_slopes(&mut s, shape.bounds(w, h), lo, cfg.max_disparity);
    s
}

fn scene(cfg: &SyntheticConfig, photos: &[Image], index: usize) -> Vec<Surface> {
    let mut rng = rng_for(cfg.seed, &[index as u64]);
    let (w, h) = (cfg.width as f32, cfg.height as f32);
    let range = cfg.max_disparity - cfg.min_disparity;
    let bg_hi = cfg.min_disparity + 0.25 * range;
    let (gx, gy, kx, ky) = tilt(&mut rng, cfg, w, h);
    let paint_bg = paint(&mut rng, photos);
    let mut bg = Surface { shape: Shape::Everywhere, d0: (cfg.min_disparity + bg_hi) / 2.0, gx: gx * 0.15, gy: gy.abs() * 0.6, kx, ky, cx: w / 2.0, cy: h / 2.0, paint: paint_bg };
    fit_slopes(&mut bg, Shape::Everywhere.bounds(w, h), cfg.min_disparity, bg_hi);
    let mut surfaces = vec![bg];
    let objects = if cfg.objects > 1 { rng.gen_range(cfg.objects.div_ceil(2)..=cfg.objects) } else { cfg.objects };
    for k in 0..objects {
        // objects spread over distinct depth bands between the background and the nearest
        let band = (k as f32 + rng.gen_range(0.2..0.8)) / objects.max(1) as f32;
        let d0 = bg_hi + band * (cfg.max_disparity - bg_hi);
        surfaces.push(object(&mut rng, cfg, photos, bg_hi, d0, false));
    }
    for _ in 0..cfg.thin_structures {
        let d0 = rng.gen_range(bg_hi..cfg.max_disparity);
        surfaces.push(object(&mut rng, cfg, photos, bg_hi, d0, true));
    }
    surfaces
}

/// The nearest surface at left-view `(x, y)` and its disparity.
fn visible_left(surfaces: &[Surface], x: f32, y: f32) -> (usize, f32) {
    let mut best = (0, surfaces[0].disparity(x, y));
    for (i, s) in surfaces.iter().enumerate().skip(1) {
        if s.shape.contains(x, y) {
            let d = s.disparity(x, y);
            if d > best.1 {
                best = (i, d);
            }
        }
    }
    best
}

/// The nearest surface at right-view `(xr, y)`: (index, its left-view x, its disparity).
fn visible_right(surfaces: &[Surface], xr: f32, y: f32) -> (usize, f32, f32) {
    let mut best = (usize::MAX, 0.0, f32::NEG_INFINITY);
    for (i, s) in surfaces.iter().enumerate() {
        let xl = s.left_x(xr, y);
        if xl.is_finite() && s.shape.contains(xl, y) {
            let d = s.disparity(xl, y);
            if d > best.2 {
                best = (i, xl, d);
            }
        }
    }
    best
}

/// One view's lighting and noise: `v ← clamp(gain·v + bias + σ·n)`.
fn expose(img: &mut Image, rng: &mut impl Rng, cfg: &SyntheticConfig) {
    if cfg.lighting == 0.0 && cfg.noise == 0.0 {
        return;
    }
    let l = cfg.lighting;
    let gain = if l > 0.0 { rng.gen_range(1.0 - l..1.0 + l) } else { 1.0 };
    let bias = if l > 0.0 { rng.gen_range(-l / 4.0..l / 4.0) } else { 0.0 };
    let sigma = if cfg.noise > 0.0 { rng.gen_range(0.0..cfg.noise) } else { 0.0 };
    let normal = Normal::new(0.0f32, sigma.max(1e-12)).expect("finite sigma");
    for v in img.data.iter_mut() {
        let n = if sigma > 0.0 { normal.sample(rng) } else { 0.0 };
        *v = (gain * *v + bias + n).clamp(0.0, 1.0);
    }
}

/// A relative texture folder that is not under the working directory is looked up in the
/// workspace (the defaults name `data/textures`, which `cargo xtask data` lays out there).
fn resolve_textures(dir: &Path) -> PathBuf {
    if dir.is_relative() && !dir.exists() {
        let there = smf_core::workspace_root().join(dir);
        if there.is_dir() {
            return there;
        }
    }
    dir.to_path_buf()
}

/// The photographs of a texture folder (PNG / JPEG, sorted by name so the order is stable).
pub fn load_textures(dir: &Path) -> Result<Vec<Image>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().and_then(|e| e.to_str()).is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg")))
        .collect();
    paths.sort();
    if paths.is_empty() {
        return Err(Error::invalid(dir.display().to_string(), "texture folder holds no PNG or JPEG photo (`cargo xtask data` lays out data/textures)"));
    }
    paths.iter().map(|p| crate::formats::read_image(p).and_then(|img| check_texture(p, img))).collect()
}

fn check_texture(path: &Path, img: Image) -> Result<Image> {
    if img.width < 16 || img.height < 16 {
        return Err(Error::invalid(path.display().to_string(), format!("texture is {}x{}, at least 16x16 needed", img.width, img.height)));
    }
    Ok(blur(&img))
}

/// A separable [1, 2, 1] / 4 blur (the optics' low-pass: photos of printed text or bricks are
/// otherwise sharper than any camera image, and aliasing would make the rendered pair inexact).
fn blur(img: &Image) -> Image {
    let (w, h) = (img.width, img.height);
    let pass = |src: &[f32], horizontal: bool| -> Vec<f32> {
        let mut out = vec![0.0; src.len()];
        for y in 0..h {
            for x in 0..w {
                let (a, b) = if horizontal { ((y * w + x.saturating_sub(1)), (y * w + (x + 1).min(w - 1))) } else { ((y.saturating_sub(1) * w + x), ((y + 1).min(h - 1) * w + x)) };
                for c in 0..3 {
                    out[(y * w + x) * 3 + c] = 0.25 * src[a * 3 + c] + 0.5 * src[(y * w + x) * 3 + c] + 0.25 * src[b * 3 + c];
                }
            }
        }
        out
    };
    let data = pass(&pass(&img.data, true), false);
    Image { width: w, height: h, channels: 3, data }
}

/// A configured generator holding its photographs.
#[derive(Debug, Clone)]
pub struct Generator {
    cfg: SyntheticConfig,
    photos: Arc<Vec<Image>>,
}

impl Generator {
    /// Check `cfg` and load its texture folder (if any).
    pub fn new(cfg: SyntheticConfig) -> Result<Self> {
        cfg.validate()?;
        let photos = match &cfg.textures {
            Some(dir) => load_textures(&resolve_textures(dir))?,
            None => Vec::new(),
        };
        Ok(Self { cfg, photos: Arc::new(photos) })
    }

    /// Render scene `index`.
    pub fn render(&self, index: usize) -> StereoSample {
        let cfg = &self.cfg;
        let surfaces = scene(cfg, &self.photos, index);
        let (w, h) = (cfg.width, cfg.height);
        let mut left = Image::filled(w, h, 3, 0.0);
        let mut right = Image::filled(w, h, 3, 0.0);
        let mut disp = vec![0.0f32; w * h];
        let mut nonocc = vec![false; w * h];
        for y in 0..h {
            let yf = y as f32;
            for x in 0..w {
                let i = y * w + x;
                let (s, d) = visible_left(&surfaces, x as f32, yf);
                surfaces[s].colour(&self.photos, x as f32, yf, &mut left.data[i * 3..i * 3 + 3]);
                disp[i] = d;
                let xr = x as f32 - d;
                // visible in the right view: inside it and no nearer surface in front
                nonocc[i] = xr >= 0.0 && xr <= (w - 1) as f32 && visible_right(&surfaces, xr, yf).2 <= d + 1e-3;
                let (r, xl, _) = visible_right(&surfaces, x as f32, yf);
                surfaces[r].colour(&self.photos, xl, yf, &mut right.data[i * 3..i * 3 + 3]);
            }
        }
        let mut rng = rng_for(cfg.seed ^ 0x5eed_11ed, &[index as u64]);
        expose(&mut left, &mut rng, cfg);
        expose(&mut right, &mut rng, cfg);
        StereoSample {
            name: format!("synthetic/{index:06}"),
            left,
            right,
            disparity: Some(DisparityMap::from_values(w, h, disp)),
            nonocc: Some(Plane { width: w, height: h, data: nonocc }),
            objects: None,
            material: None,
            calibration: None,
        }
    }
}

/// Render scene `index` of `cfg` (loads the texture folder on each call: use a [`Generator`] or
/// [`SyntheticDataset`] for many scenes).
pub fn generate(cfg: &SyntheticConfig, index: usize) -> Result<StereoSample> {
    Ok(Generator::new(cfg.clone())?.render(index))
}

/// The generator as a [`Dataset`] of `cfg.length` scenes.
#[derive(Debug, Clone)]
pub struct SyntheticDataset {
    generator: Generator,
}

impl SyntheticDataset {
    /// Check `cfg`, load its textures and wrap it.
    pub fn new(cfg: SyntheticConfig) -> Result<Self> {
        Ok(Self { generator: Generator::new(cfg)? })
    }
}

impl Dataset for SyntheticDataset {
    fn len(&self) -> usize {
        self.generator.cfg.length
    }

    fn get(&self, index: usize) -> Result<StereoSample> {
        if index >= self.len() {
            return Err(Error::invalid("synthetic", format!("index {index} out of range (len {})", self.len())));
        }
        Ok(self.generator.render(index))
    }

    fn name(&self) -> &str {
        "synthetic"
    }
}
