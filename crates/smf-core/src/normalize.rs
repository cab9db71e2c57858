//! ImageNet normalisation, the input convention of SAM, DINOv2 and Depth-Anything-V2
//! (SAM's pixel mean/std on 0..255 equal ImageNet's on 0..1).

use tch::{Kind, Tensor};

/// ImageNet channel means (RGB, on 0..1).
pub const IMAGENET_MEAN: [f64; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations (RGB, on 0..1).
pub const IMAGENET_STD: [f64; 3] = [0.229, 0.224, 0.225];

/// `[1, 3, 1, 1]` of `v` in `like`'s kind and device, made by `full` (a tensor copied from host
/// memory would be recorded by the TorchScript tracer as zeros: `smf export` traces through this).
fn channel_vector(v: [f64; 3], like: &Tensor) -> Tensor {
    let opts = (like.kind(), like.device());
    Tensor::cat(&v.map(|c| Tensor::full([1, 1, 1, 1], c, opts)), 1)
}

/// `[B, 3, H, W]` RGB in 0..1 → ImageNet-normalised.
pub fn imagenet_normalize(x: &Tensor) -> Tensor {
    let x = if x.kind() == Kind::Float || x.kind() == Kind::Double { x.shallow_clone() } else { x.to_kind(Kind::Float) };
    (&x - channel_vector(IMAGENET_MEAN, &x)) / channel_vector(IMAGENET_STD, &x)
}

/// The inverse of [`imagenet_normalize`].
pub fn imagenet_denormalize(x: &Tensor) -> Tensor {
    x * channel_vector(IMAGENET_STD, x) + channel_vector(IMAGENET_MEAN, x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn matches_hand_computed_values_and_inverts() {
        let x = Tensor::from_slice(&[0.485f32, 1.0, 0.0]).view([1, 3, 1, 1]);
        let n = imagenet_normalize(&x);
        let v: Vec<f32> = Vec::try_from(n.flatten(0, -1)).unwrap();
        assert!(v[0].abs() < 1e-6);
        assert!((v[1] - (1.0 - 0.456) / 0.224).abs() < 1e-5);
        assert!((v[2] + 0.406 / 0.225).abs() < 1e-5);
        let r = Tensor::rand([2, 3, 4, 5], (Kind::Float, Device::Cpu));
        assert!(imagenet_denormalize(&imagenet_normalize(&r)).allclose(&r, 1e-6, 1e-6, false));
    }
}
