//! Bilinear resampling of an image through a [`RectifyMap`] (`cv::remap` with `INTER_LINEAR`
//! and a constant black border, in float instead of OpenCV's 5-bit fixed-point weights).

use super::RectifyMap;
use crate::Image;
use smf_core::{Error, Result};

/// Value of channel `c` at the integer pixel `(x, y)`, 0 outside the image.
fn tap(img: &Image, x: i64, y: i64, c: usize) -> f32 {
    if x < 0 || y < 0 || x >= img.width as i64 || y >= img.height as i64 {
        return 0.0;
    }
    img.data[(y as usize * img.width + x as usize) * img.channels + c]
}

/// The image `out[i] = img(map.x[i], map.y[i])`, bilinear, black where the source is outside.
pub fn remap_bilinear(img: &Image, map: &RectifyMap) -> Result<Image> {
    if map.x.len() != map.width * map.height || map.y.len() != map.x.len() {
        return Err(Error::invalid("remap", "the map's buffers do not match its size"));
    }
    let ch = img.channels;
    let mut data = Vec::with_capacity(map.x.len() * ch);
    for (&sx, &sy) in map.x.iter().zip(&map.y) {
        if !(sx.is_finite() && sy.is_finite()) || sx < -1.0 || sy < -1.0 || sx > img.width as f32 || sy > img.height as f32 {
            data.extend(std::iter::repeat_n(0.0, ch));
            continue;
        }
        let (x0, y0) = (sx.floor(), sy.floor());
        let (ax, ay) = (sx - x0, sy - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        for c in 0..ch {
            let top = tap(img, x0, y0, c) * (1.0 - ax) + tap(img, x0 + 1, y0, c) * ax;
            let bottom = tap(img, x0, y0 + 1, c) * (1.0 - ax) + tap(img, x0 + 1, y0 + 1, c) * ax;
            data.push(top * (1.0 - ay) + bottom * ay);
        }
    }
    Ok(Image { width: map.width, height: map.height, channels: ch, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_and_half_pixel_shift() {
        let img = Image { width: 3, height: 2, channels: 1, data: vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0] };
        let map = |dx: f32| RectifyMap {
            width: 3,
            height: 2,
            x: (0..6).map(|i| (i % 3) as f32 + dx).collect(),
            y: (0..6).map(|i| (i / 3) as f32).collect(),
        };
        assert_eq!(remap_bilinear(&img, &map(0.0)).unwrap().data, img.data);
        let half = remap_bilinear(&img, &map(0.5)).unwrap().data;
        assert_eq!(half, vec![0.5, 1.5, 1.0, 3.5, 4.5, 2.5]);
    }
}
