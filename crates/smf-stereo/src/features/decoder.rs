//! CFNet's FPN decoder (`upconv6 … iconv2`): at each level, nearest ×2 upsampling + conv + norm + Mish
//! of the coarser map, concatenated with the encoder map of this level, fused by conv + norm + Mish.

use super::trunk::Levels;
use crate::layers::{mish, ConvBn, ConvBnMish, ConvSpec};
use tch::nn::{self, ModuleT};
use tch::Tensor;

/// `nn.Sequential(nn.Upsample(scale_factor=2), convbn(cin, cout), Mish())`: the conv at `<p>.1`.
#[derive(Debug)]
struct UpConv(ConvBn);

impl ModuleT for UpConv {
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        let (h, w) = (x.size()[2], x.size()[3]);
        mish(&x.upsample_nearest2d([2 * h, 2 * w], None, None).apply_t(&self.0, train))
    }
}

/// `upconv{6,5,4,3}` and `iconv{5,4,3,2}` for encoder widths `w = [_, c2, c3, c4, c5, c6]`.
#[derive(Debug)]
pub struct Decoder {
    up: Vec<UpConv>,
    fuse: Vec<ConvBnMish>,
}

impl Decoder {
    /// Names as in CFNet: `upconv6.1.{0,1}`, `iconv5.0.{0,1}`, …
    pub fn new(p: &nn::Path, widths: &[i64; 6]) -> Self {
        let (mut up, mut fuse) = (Vec::new(), Vec::new());
        for level in (3..=6).rev() {
            let (coarse, fine) = (widths[level - 1], widths[level - 2]);
            up.push(UpConv(ConvBn::new(p / format!("upconv{level}") / "1", ConvSpec::d2(coarse, fine, 3, 1, 1))));
            fuse.push(ConvBnMish::new(p / format!("iconv{}", level - 1), ConvSpec::d2(2 * fine, fine, 3, 1, 1)));
        }
        Self { up, fuse }
    }

    /// Encoder levels (1/2 … 1/32) → decoded levels: `[decov_2, decov_3, decov_4, decov_5, l6]`.
    pub fn forward_t(&self, enc: &Levels, train: bool) -> Levels {
        let mut coarse = enc[4].shallow_clone();
        let mut out = vec![enc[4].shallow_clone()];
        for (i, (up, fuse)) in self.up.iter().zip(&self.fuse).enumerate() {
            let skip = &enc[3 - i];
            coarse = Tensor::cat(&[skip.shallow_clone(), coarse.apply_t(up, train)], 1).apply_t(fuse, train);
            out.push(coarse.shallow_clone());
        }
        out.reverse();
        out.try_into().expect("five levels")
    }
}
