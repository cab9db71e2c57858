//! Backbones other than SAM: a user's own [`Backbone`] (a test double with patch 8, so its grid is
//! resized to the 1/16 MLA grid) and smf-vfm's DINOv2 (patch 14: the image is resized for it).

use smf_core::Backbone;
use smf_stereo::{BackboneConfig, SmFormer, StereoConfig};
use tch::nn::{self, VarStore};
use tch::{Device, Kind, Tensor};

/// Two taps from one 8 × 8 conv of stride 8 (its weight and bias): `[B, 3, H, W]` →
/// `[B, 16, H/8, W/8]` twice (the second squared).
#[derive(Debug)]
struct PatchConv {
    ws: Tensor,
    bs: Tensor,
}

impl PatchConv {
    fn of(conv: &nn::Conv2D) -> Self {
        Self { ws: conv.ws.shallow_clone(), bs: conv.bs.as_ref().unwrap().shallow_clone() }
    }

    fn maps(&self, images: &Tensor) -> [Tensor; 2] {
        let f = images.conv2d(&self.ws, Some(&self.bs), [8, 8], [0, 0], [1, 1], 1);
        [f.shallow_clone(), f.square()]
    }
}

impl Backbone for PatchConv {
    fn patch_size(&self) -> i64 {
        8
    }
    fn out_channels(&self) -> Vec<i64> {
        vec![16, 16]
    }
    fn forward_features(&self, images: &Tensor, _train: bool) -> Vec<Tensor> {
        self.maps(images).into()
    }
    fn var_prefix(&self) -> &str {
        "custom"
    }
}

#[test]
fn a_user_backbone_plugs_in_and_its_grid_is_resized_to_one_sixteenth() {
    tch::manual_seed(0);
    let cfg = StereoConfig::preset("tiny").unwrap();
    let vs = VarStore::new(Device::Cpu);
    let conv = nn::conv2d(vs.root() / "custom", 3, 16, 8, nn::ConvConfig { stride: 8, ..Default::default() });
    let model = SmFormer::new(&vs.root(), &cfg, Some(Box::new(PatchConv::of(&conv)))).unwrap();
    let x = Tensor::randn([1, 3, 64, 128], (Kind::Float, Device::Cpu));
    let maps = model.backbone_features(&x).unwrap().unwrap();
    assert_eq!(maps.iter().map(|m| m.size()).collect::<Vec<_>>(), [vec![1, 16, 4, 8], vec![1, 16, 4, 8]]);
    assert!(!maps[0].requires_grad(), "a frozen backbone runs without autograd");
    let out = tch::no_grad(|| model.forward_t(&x, &x.flip([3]), false)).unwrap();
    assert_eq!(out.disparity.size(), [1, 64, 128]);
    assert!(model.forward_t(&x, &x, false).is_ok());
    let e = model.forward_t(&x.narrow(3, 0, 100), &x.narrow(3, 0, 100), false).unwrap_err().to_string();
    assert!(e.contains("left image") && e.contains("multiples of 32"), "{e}");
    assert_eq!(model.apply_trainability(&vs), 2, "the custom backbone's weight and bias are frozen");
    // `grid_stride = 32`: the backbone is fed the image resized to 2x4 patches of 8 (16x32 px),
    // its maps upsampled to the 1/16 grid
    let mut coarse_cfg = cfg.clone();
    coarse_cfg.backbone.as_mut().unwrap().grid_stride = 32;
    let coarse = SmFormer::new(&VarStore::new(Device::Cpu).root(), &coarse_cfg, Some(Box::new(PatchConv::of(&conv)))).unwrap();
    let got = coarse.backbone_features(&x).unwrap().unwrap();
    let want = tch::no_grad(|| PatchConv::of(&conv).maps(&x.upsample_bilinear2d([16, 32], false, None, None))).map(|m| m.upsample_bilinear2d([4, 8], false, None, None));
    assert!(got.iter().zip(&want).all(|(g, w)| g.size() == [1, 16, 4, 8] && g.allclose(w, 1e-5, 1e-6, false)), "the coarse grid's input");
}

#[test]
fn dinov2_patch_14_is_fed_a_resized_image_and_returns_the_sixteenth_grid() {
    tch::manual_seed(0);
    let mut cfg = StereoConfig::preset("tiny").unwrap();
    cfg.backbone = Some(BackboneConfig { preset: "dinov2_tiny".into(), checkpoint: None, grid_stride: 16 });
    let vs = VarStore::new(Device::Cpu);
    let model = SmFormer::build(&vs, &cfg).unwrap();
    let x = smf_core::imagenet_normalize(&Tensor::rand([1, 3, 64, 96], (Kind::Float, Device::Cpu)));
    let maps = model.backbone_features(&x).unwrap().unwrap();
    assert!(maps.iter().all(|m| m.size()[2..] == [4, 6]), "{:?}", maps.iter().map(|m| m.size()).collect::<Vec<_>>());
    let out = tch::no_grad(|| model.forward_t(&x, &x, false)).unwrap();
    assert_eq!(out.disparity.size(), [1, 64, 96]);
    assert_eq!(out.disparity.isfinite().all().int64_value(&[]), 1);
    // `grid_stride = 32`: the ViT sees a 2x3 patch grid (28x42 px), its maps upsampled to the same 1/16 grid
    cfg.backbone.as_mut().unwrap().grid_stride = 32;
    tch::manual_seed(0); // the same weights as `model`
    let coarse = SmFormer::build(&VarStore::new(Device::Cpu), &cfg).unwrap();
    let coarse_maps = coarse.backbone_features(&x).unwrap().unwrap();
    assert!(coarse_maps.iter().zip(&maps).all(|(c, m)| c.size() == m.size() && !c.allclose(m, 1e-4, 1e-4, false)));
    let small = smf_core::imagenet_normalize(&Tensor::rand([1, 3, 28, 42], (Kind::Float, Device::Cpu)));
    assert!(coarse.backbone_features(&small).is_err(), "the input stays a multiple of 16");
    cfg.backbone.as_mut().unwrap().grid_stride = 24;
    let err = cfg.validate().unwrap_err().to_string();
    assert!(err.contains("backbone.grid_stride") && err.contains("24"), "{err}");
}
