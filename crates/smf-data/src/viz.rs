//! Colour-mapped disparity and error images, with the KITTI devkit's colour maps
//! (`disp_to_color`: dark blue = far → red/white = near; `disp_error_image`: log-scaled error
//! bands, blue = small, red = large). Invalid pixels are black.

use crate::{DisparityMap, Image};

/// The devkit's disparity map: `(r, g, b, weight)` control points.
const DISP_MAP: [[f32; 4]; 8] = [
    [0., 0., 0., 114.],
    [0., 0., 1., 185.],
    [1., 0., 0., 114.],
    [1., 0., 1., 174.],
    [0., 1., 0., 114.],
    [0., 1., 1., 185.],
    [1., 1., 0., 114.],
    [1., 1., 1., 0.],
];

/// One value in 0..1 through the devkit map.
fn disp_color(v: f32) -> [f32; 3] {
    let total: f32 = DISP_MAP[..7].iter().map(|c| c[3]).sum();
    let v = v.clamp(0.0, 1.0);
    let mut start = 0.0;
    for i in 0..7 {
        let w = DISP_MAP[i][3] / total;
        if v <= start + w || i == 6 {
            let t = ((v - start) / w).clamp(0.0, 1.0);
            let (a, b) = (DISP_MAP[i], DISP_MAP[i + 1]);
            return [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t];
        }
        start += w;
    }
    [1.0, 1.0, 1.0]
}

/// The largest valid, finite value of `disp` (`None` when it has none).
pub fn valid_max(disp: &DisparityMap) -> Option<f32> {
    disp.data.iter().zip(&disp.valid).filter(|(v, ok)| **ok && v.is_finite()).map(|(v, _)| *v).reduce(f32::max)
}

/// The disparity [`colorize`] maps to white: `max`, or the largest valid value.
pub fn colour_max(disp: &DisparityMap, max: Option<f32>) -> f32 {
    max.unwrap_or_else(|| valid_max(disp).unwrap_or(0.0).max(1e-6))
}

/// Colour-map a disparity (values with `valid` false, or non-finite, are black); `max` is the
/// disparity mapped to white (default: the largest valid value).
pub fn colorize(disp: &DisparityMap, max: Option<f32>) -> Image {
    let ok = |i: usize| disp.valid[i] && disp.data[i].is_finite();
    let max = colour_max(disp, max);
    let mut data = Vec::with_capacity(disp.data.len() * 3);
    for i in 0..disp.data.len() {
        data.extend(if ok(i) { disp_color(disp.data[i] / max) } else { [0.0; 3] });
    }
    Image { width: disp.width, height: disp.height, channels: 3, data }
}

/// 5×7 glyphs of the colour bar's labels (one row per byte, bit 4 = leftmost column).
const GLYPHS: [(char, [u8; 7]); 13] = [
    ('0', [0x0e, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0e]),
    ('1', [0x04, 0x0c, 0x04, 0x04, 0x04, 0x04, 0x0e]),
    ('2', [0x0e, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1f]),
    ('3', [0x1f, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0e]),
    ('4', [0x02, 0x06, 0x0a, 0x12, 0x1f, 0x02, 0x02]),
    ('5', [0x1f, 0x10, 0x1e, 0x01, 0x01, 0x11, 0x0e]),
    ('6', [0x06, 0x08, 0x10, 0x1e, 0x11, 0x11, 0x0e]),
    ('7', [0x1f, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08]),
    ('8', [0x0e, 0x11, 0x11, 0x0e, 0x11, 0x11, 0x0e]),
    ('9', [0x0e, 0x11, 0x11, 0x0f, 0x01, 0x02, 0x0c]),
    ('.', [0x00, 0x00, 0x00, 0x00, 0x00, 0x0c, 0x0c]),
    ('p', [0x00, 0x00, 0x1e, 0x11, 0x1e, 0x10, 0x10]),
    ('x', [0x00, 0x00, 0x11, 0x0a, 0x04, 0x0a, 0x11]),
];
/// Pixels per glyph dot.
const DOT: usize = 2;
/// The bar's and the labels' heights, and the margin around them.
const BAR: usize = 12;
const MARGIN: usize = 6;

/// Width in pixels of `text` in the label font.
fn text_width(text: &str) -> usize {
    text.chars().count() * 6 * DOT
}

/// Draw `text` (digits, `.`, `p`, `x`, spaces) in black with its top-left at `(x, y)`,
/// clipped to `img`.
fn draw_text(img: &mut Image, text: &str, x: usize, y: usize) {
    for (k, c) in text.chars().enumerate() {
        let Some((_, rows)) = GLYPHS.iter().find(|(g, _)| *g == c) else { continue };
        for (r, bits) in rows.iter().enumerate() {
            for col in (0..5).filter(|col| bits & (0x10 >> col) != 0) {
                for (dy, dx) in (0..DOT).flat_map(|dy| (0..DOT).map(move |dx| (dy, dx))) {
                    let (px, py) = (x + (k * 6 + col) * DOT + dx, y + r * DOT + dy);
                    if px < img.width && py < img.height {
                        img.data[(py * img.width + px) * 3..][..3].fill(0.0);
                    }
                }
            }
        }
    }
}

/// `img` (a colour-mapped disparity, white at `max` px) with a strip under it: the colour map
/// from 0 to `max` and its range in px (`0`, the middle, `<max> px`).
pub fn with_colour_bar(img: &Image, max: f32) -> Image {
    let strip = MARGIN + BAR + MARGIN + 7 * DOT + MARGIN;
    let (w, h) = (img.width, img.height + strip);
    let mut out = Image { width: w, height: h, channels: 3, data: vec![1.0; w * h * 3] };
    out.data[..img.data.len()].copy_from_slice(&img.data);
    let (x0, x1) = (MARGIN.min(w / 4), w.saturating_sub(MARGIN.min(w / 4)));
    for x in x0..x1 {
        let c = disp_color((x - x0) as f32 / (x1 - x0).saturating_sub(1).max(1) as f32);
        for y in img.height + MARGIN..img.height + MARGIN + BAR {
            out.data[(y * w + x) * 3..][..3].copy_from_slice(&c);
        }
    }
    let y = img.height + MARGIN + BAR + MARGIN;
    let label = |v: f32| if max < 10.0 { format!("{v:.1}") } else { format!("{v:.0}") };
    let right = format!("{} px", label(max));
    draw_text(&mut out, "0", x0, y);
    let middle = label(max / 2.0);
    let mid_x = (x0 + x1) / 2 - text_width(&middle) / 2;
    if text_width("0") + text_width(&middle) + text_width(&right) + 4 * DOT * 6 <= x1 - x0 {
        draw_text(&mut out, &middle, mid_x, y);
    }
    draw_text(&mut out, &right, x1.saturating_sub(text_width(&right)), y);
    out
}

/// The devkit's error bands: `(lower, upper, r, g, b)` with errors in px (scaled by 3 px / 5 %).
const ERROR_BANDS: [[f32; 5]; 10] = [
    [0.0, 0.1875, 49., 54., 149.],
    [0.1875, 0.375, 69., 117., 180.],
    [0.375, 0.75, 116., 173., 209.],
    [0.75, 1.5, 171., 217., 233.],
    [1.5, 3., 224., 243., 248.],
    [3., 6., 254., 224., 144.],
    [6., 12., 253., 174., 97.],
    [12., 24., 244., 109., 67.],
    [24., 48., 215., 48., 39.],
    [48., f32::INFINITY, 165., 0., 38.],
];

/// The error image of `pred` against `gt` (KITTI's `disp_error_image`, τ = 3 px / 5 %): each
/// valid GT pixel is coloured by `min(|e| / 3, |e| / (0.05 · gt))`; pixels without GT are black.
pub fn error_image(pred: &[f32], gt: &DisparityMap) -> Image {
    let mut data = Vec::with_capacity(gt.data.len() * 3);
    for i in 0..gt.data.len() {
        let (g, p) = (gt.data[i], pred.get(i).copied().unwrap_or(f32::NAN));
        if !gt.valid[i] || !g.is_finite() {
            data.extend([0.0; 3]);
            continue;
        }
        let e = if p.is_finite() { (p - g).abs() } else { f32::INFINITY };
        let scaled = (e / 3.0).min(e / (0.05 * g.abs()).max(1e-6));
        let band = ERROR_BANDS.iter().find(|b| scaled >= b[0] && scaled < b[1]).unwrap_or(&ERROR_BANDS[9]);
        data.extend([band[2] / 255.0, band[3] / 255.0, band[4] / 255.0]);
    }
    Image { width: gt.width, height: gt.height, channels: 3, data }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ends_of_the_map_and_invalid_pixels() {
        let d = DisparityMap { width: 3, height: 1, data: vec![0.0, 10.0, 5.0], valid: vec![true, true, false] };
        let img = colorize(&d, None);
        assert_eq!(&img.data[0..3], &[0.0, 0.0, 0.0]); // 0 → black end of the map
        assert!(img.data[3..6].iter().all(|c| (c - 1.0).abs() < 1e-5), "{:?}", &img.data[3..6]); // max → white
        assert_eq!(&img.data[6..9], &[0.0, 0.0, 0.0]); // invalid → black
        let mid = disp_color(0.5);
        assert!(mid.iter().all(|c| (0.0..=1.0).contains(c)));
    }

    #[test]
    fn the_colour_bar_spans_the_map_and_labels_the_range() {
        let d = DisparityMap { width: 200, height: 10, data: (0..2000).map(|i| (i % 200) as f32 * 0.5).collect(), valid: vec![true; 2000] };
        let max = colour_max(&d, None);
        assert_eq!(max, 99.5);
        let img = with_colour_bar(&colorize(&d, Some(max)), max);
        assert_eq!((img.width, img.height), (200, 10 + MARGIN * 3 + BAR + 7 * DOT));
        let px = |x: usize, y: usize| img.data[(y * 200 + x) * 3..][..3].to_vec();
        let bar = 10 + MARGIN + BAR / 2;
        assert_eq!(px(MARGIN, bar), disp_color(0.0).to_vec(), "the bar starts at 0");
        assert_eq!(px(200 - MARGIN - 1, bar), disp_color(1.0).to_vec(), "and ends at max");
        let text = (10 + MARGIN * 2 + BAR..img.height).flat_map(|y| (0..200).map(move |x| (x, y)));
        let black = text.filter(|&(x, y)| px(x, y) == [0.0; 3]).count();
        assert!(black > 50, "labels drawn: {black} black pixels");
        // "99.5 px" is drawn at the right end, "0" at the left
        assert!((200 - MARGIN - text_width("99.5 px")..200 - MARGIN).any(|x| (0..7 * DOT).any(|y| px(x, 10 + 2 * MARGIN + BAR + y) == [0.0; 3])));
        let tiny = with_colour_bar(&colorize(&DisparityMap { width: 3, height: 1, data: vec![1.0; 3], valid: vec![true; 3] }, None), 1.0);
        assert_eq!(tiny.width, 3, "a tiny image still gets its bar, clipped");
    }

    #[test]
    fn error_bands_follow_the_devkit() {
        let gt = DisparityMap { width: 3, height: 1, data: vec![50.0, 50.0, 50.0], valid: vec![true, true, false] };
        let img = error_image(&[50.1, 80.0, 1.0], &gt);
        // 0.1 px → scaled 0.033 → first (dark blue) band; 30 px → scaled 10 → (253,174,97)
        assert!((img.data[0] - 49.0 / 255.0).abs() < 1e-6);
        assert!((img.data[3] - 253.0 / 255.0).abs() < 1e-6 && (img.data[4] - 174.0 / 255.0).abs() < 1e-6);
        assert_eq!(&img.data[6..9], &[0.0, 0.0, 0.0]);
    }
}
