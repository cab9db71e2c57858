//! CFNet's cost head (§3.1): fused low-resolution cost volume (group-wise correlation + concatenation
//! at 1/8, 1/16, 1/32, combined by `hourglassup`), then the uncertainty-based cascade at 1/4 and 1/2
//! (hypotheses from the previous stage's mean and variance, warped volumes, hourglasses), classifiers
//! and soft-argmax regression. Parameter names are CFNet's (`dres0`, `combine1`, `confidence0_s3`, …);
//! both branches of SMFormer share this module (§3, Fig. overview).

use crate::config::CostConfig;
use crate::features::FeaturePyramid;
use crate::guidance::Hints;
use crate::hourglass::{Hourglass, HourglassUp};
use crate::layers::{channels_last_3d, pytorch_kernels, Classifier, DoubleConv3d};
use crate::output::StereoOutput;
use crate::regression::{disparity_values, regress, soft_argmax, variance};
use crate::sampler::{sample_stage, Uncertainty};
use crate::volume::{concat_volume, gwc_volume, warped_volume};
use smf_core::autocast::{fp32, Island};
use smf_core::profile::span;
use smf_core::{Error, Result};
use tch::nn;
use tch::{Kind, Tensor};

/// `pre` (`*0*`), residual (`*1*`) and two hourglasses of one cascade stage.
#[derive(Debug)]
struct Stage {
    pre: DoubleConv3d,
    res: DoubleConv3d,
    hg1: Hourglass,
    hg2: Hourglass,
    classif0: Classifier,
    classifmid: Classifier,
    classif1: Classifier,
}

/// The costs a stage computes on its volume: after the residual pair, after each hourglass.
struct StageCosts {
    cost0: Tensor,
    out1: Tensor,
    out2: Tensor,
}

impl Stage {
    fn new(p: &nn::Path, s: &str, cin: i64, c: i64) -> Self {
        Self {
            pre: DoubleConv3d::new(p / format!("confidence0_{s}"), cin, c, true),
            res: DoubleConv3d::new(p / format!("confidence1_{s}"), c, c, false),
            hg1: Hourglass::new(p / format!("confidence2_{s}"), c),
            hg2: Hourglass::new(p / format!("confidence3_{s}"), c),
            classif0: Classifier::new(p / format!("confidence_classif0_{s}"), c),
            classifmid: Classifier::new(p / format!("confidence_classifmid_{s}"), c),
            classif1: Classifier::new(p / format!("confidence_classif1_{s}"), c),
        }
    }

    fn forward_t(&self, volume: &Tensor, train: bool) -> StageCosts {
        let c0 = volume.apply_t(&self.pre, train);
        let cost0 = c0.apply_t(&self.res, train) + &c0;
        let out1 = cost0.apply_t(&self.hg1, train);
        let out2 = out1.apply_t(&self.hg2, train);
        StageCosts { cost0, out1, out2 }
    }
}

/// A classifier's cost logits, in float32 under autocast ([`Island::Regression`]): bf16 keeps 8
/// bits of a logit, and the softmax turns that into a relative error of the weights of up to
/// |logit| · 2⁻⁸ (docs/accuracy.md, "bf16 on the CPU").
fn logits(classif: &Classifier, cost: &Tensor, train: bool) -> Tensor {
    fp32(Island::Regression, cost.device(), |f| f.cast(cost).apply_t(classif, train))
}

/// Softmax over the K hypotheses of `classif`'s logits and regression at them → `[B, 1, H, W]`
/// (and the probabilities).
fn regress_at(classif: &Classifier, cost: &Tensor, samples: &Tensor, train: bool) -> (Tensor, Tensor) {
    let p = logits(classif, cost, train).softmax(1, Kind::Float);
    (regress(&p, samples), p)
}

/// [`sample_stage`] in float32 under autocast ([`Island::Sampling`]).
fn sample(mean: &Tensor, std: &Tensor, u: &Uncertainty, size: [i64; 2], samples: i64, maxdisp: i64, level: u32) -> Tensor {
    fp32(Island::Sampling, mean.device(), |f| {
        let u = Uncertainty { gamma: &f.cast(u.gamma), beta: &f.cast(u.beta) };
        sample_stage(&f.cast(mean), &f.cast(std), &u, size, samples, maxdisp, level)
    })
}

/// `sqrt(Σ p (d − μ)²)` without autograd (it only steers the sampler).
fn spread(p: &Tensor, values: &Tensor, mean: &Tensor) -> Tensor {
    tch::no_grad(|| variance(p, values, mean).sqrt())
}

/// CFNet's cost volumes + aggregation + cascade + regression.
#[derive(Debug)]
pub struct CostHead {
    cfg: CostConfig,
    dres0: DoubleConv3d,
    dres1: DoubleConv3d,
    dres0_5: DoubleConv3d,
    dres1_5: DoubleConv3d,
    dres0_6: DoubleConv3d,
    dres1_6: DoubleConv3d,
    combine1: HourglassUp,
    dres3: Hourglass,
    s3: Stage,
    s2: Stage,
    classif0: Classifier,
    classif1: Classifier,
    classif2: Classifier,
    gamma_s3: Tensor,
    beta_s3: Tensor,
    gamma_s2: Tensor,
    beta_s2: Tensor,
}

impl CostHead {
    /// Under `p` (CFNet's root). `concat_channels` is the width of `concat3..6` (`concat2` has half).
    ///
    /// γ and β of both stages are stored (official checkpoints carry them) but not trained: CFNet
    /// declares them `nn.Parameter`, yet its integer cast of the hypotheses cuts them off the graph,
    /// so they never receive a gradient there either.
    pub fn new(p: &nn::Path, cfg: &CostConfig, concat_channels: i64) -> Self {
        let (g, c, cc) = (cfg.num_groups, cfg.channels, concat_channels);
        let v = g + 2 * cc;
        Self {
            cfg: cfg.clone(),
            dres0: DoubleConv3d::new(p / "dres0", v, c, true),
            dres1: DoubleConv3d::new(p / "dres1", c, c, false),
            dres0_5: DoubleConv3d::new(p / "dres0_5", v, 2 * c, true),
            dres1_5: DoubleConv3d::new(p / "dres1_5", 2 * c, 2 * c, false),
            dres0_6: DoubleConv3d::new(p / "dres0_6", v, 2 * c, true),
            dres1_6: DoubleConv3d::new(p / "dres1_6", 2 * c, 2 * c, false),
            combine1: HourglassUp::new(p / "combine1", c),
            dres3: Hourglass::new(p / "dres3", c),
            s3: Stage::new(p, "s3", v + 1, c),
            s2: Stage::new(p, "s2", g / 2 + cc + 1, c / 2),
            classif0: Classifier::new(p / "classif0", c),
            classif1: Classifier::new(p / "classif1", c),
            classif2: Classifier::new(p / "classif2", c),
            gamma_s3: p.zeros_no_train("gamma_s3", &[1]),
            beta_s3: p.zeros_no_train("beta_s3", &[1]),
            gamma_s2: p.zeros_no_train("gamma_s2", &[1]),
            beta_s2: p.zeros_no_train("beta_s2", &[1]),
        }
    }

    /// The cost-volume numbers.
    pub fn config(&self) -> &CostConfig {
        &self.cfg
    }

    fn check(&self, fl: &FeaturePyramid, fr: &FeaturePyramid, size: [i64; 2]) -> Result<()> {
        for (i, (views, name)) in [(&fl.gwc, "gw"), (&fl.concat, "concat"), (&fr.gwc, "gw"), (&fr.concat, "concat")].iter().enumerate() {
            for (lvl, t) in views.iter().enumerate() {
                let s = t.size();
                let want = [size[0] >> (lvl + 1), size[1] >> (lvl + 1)];
                if s.len() != 4 || s[2..] != want {
                    let view = if i < 2 { "left" } else { "right" };
                    return Err(Error::shape(format!("{view} {name}{} features", lvl + 2), format!("[B, C, {}, {}]", want[0], want[1]), s));
                }
            }
        }
        Ok(())
    }

    /// The volume in the aggregation's memory layout.
    fn layout(&self, v: Tensor) -> Tensor {
        if self.cfg.channels_last {
            channels_last_3d(&v)
        } else {
            v
        }
    }

    /// The fixed-range volume of level `i` (2 = 1/8, 3 = 1/16, 4 = 1/32) over `maxdisp / 2^(i+1)`
    /// disparities, modulated by `hints` when given.
    fn fused_volume(&self, fl: &FeaturePyramid, fr: &FeaturePyramid, i: usize, hints: Option<&Hints>) -> Result<Tensor> {
        let depth = self.cfg.maxdisp >> (i + 1);
        let vol = fp32(Island::Volumes, fl.gwc[i].device(), |f| -> Result<Tensor> {
            let gwc = gwc_volume(&f.cast(&fl.gwc[i]), &f.cast(&fr.gwc[i]), depth, self.cfg.num_groups)?;
            let vol = Tensor::cat(&[gwc, concat_volume(&f.cast(&fl.concat[i]), &f.cast(&fr.concat[i]), depth)?], 1);
            match hints {
                Some(h) => Ok(vol * h.range_weights(depth, 1 << (i + 1))?),
                None => Ok(vol),
            }
        })?;
        Ok(self.layout(vol))
    }

    /// The cascade's volume at `samples` from pyramid level `i`, in float32 under autocast
    /// ([`Island::Volumes`]); with `hints`, its feature channels (not the hypothesis channel) are
    /// modulated.
    fn warped(&self, fl: &FeaturePyramid, fr: &FeaturePyramid, i: usize, samples: &Tensor, groups: i64, hints: Option<&Hints>) -> Result<Tensor> {
        fp32(Island::Volumes, samples.device(), |f| {
            let c = |t: &Tensor| f.cast(t);
            let vol = warped_volume((&c(&fl.gwc[i]), &c(&fr.gwc[i])), (&c(&fl.concat[i]), &c(&fr.concat[i])), &c(samples), groups)?;
            let Some(h) = hints else { return Ok(vol) };
            let n = vol.size()[1] - 1;
            Ok(Tensor::f_cat(&[vol.narrow(1, 0, n) * h.weights(&c(samples), 1 << (i + 1))?, vol.narrow(1, n, 1)], 1)?)
        })
    }

    /// Left and right pyramids of an `H × W` pair (H, W multiples of 32) → disparities at `H × W`.
    pub fn forward_t(&self, fl: &FeaturePyramid, fr: &FeaturePyramid, size: [i64; 2], train: bool) -> Result<StereoOutput> {
        self.forward_maps(fl, fr, size, train, train)
    }

    /// [`CostHead::forward_t`] choosing apart whether BatchNorm runs in training mode (`train`) and
    /// whether the nine training maps are made (`maps`): a training step's passes that only need
    /// the final disparity (the augmented branch, the right view) skip the two full-range soft-argmax
    /// maps and the cascade's extra classifiers.
    pub fn forward_maps(&self, fl: &FeaturePyramid, fr: &FeaturePyramid, size: [i64; 2], train: bool, maps: bool) -> Result<StereoOutput> {
        self.forward_guided(fl, fr, size, train, maps, None)
    }

    /// [`CostHead::forward_maps`] with every cost volume modulated by disparity `hints` at the
    /// input's size ([`crate::guidance`]; `None`: the paper's network). In PyTorch's default layout
    /// (`channels_last = false`) the 3-D convolutions run on PyTorch's own kernels
    /// ([`pytorch_kernels`]), so that the head reproduces PyTorch's numbers.
    pub fn forward_guided(&self, fl: &FeaturePyramid, fr: &FeaturePyramid, size: [i64; 2], train: bool, maps: bool, hints: Option<&Hints>) -> Result<StereoOutput> {
        let run = || self.guided(fl, fr, size, train, maps, hints);
        if self.cfg.channels_last {
            run()
        } else {
            pytorch_kernels(run)
        }
    }

    fn guided(&self, fl: &FeaturePyramid, fr: &FeaturePyramid, size: [i64; 2], train: bool, maps: bool, hints: Option<&Hints>) -> Result<StereoOutput> {
        self.check(fl, fr, size)?;
        let [h, w] = size;
        let residual = |pre: &DoubleConv3d, res: &DoubleConv3d, v: Tensor| {
            let _s = span("head.aggregation_1/8-1/32");
            let c = v.apply_t(pre, train);
            c.apply_t(res, train) + c
        };
        let volume = |i: usize, name: &'static str| {
            let _s = span(name);
            self.fused_volume(fl, fr, i, hints)
        };
        let cost0_4 = residual(&self.dres0, &self.dres1, volume(2, "head.volume_1/8")?);
        let cost0_5 = residual(&self.dres0_5, &self.dres1_5, volume(3, "head.volume_1/16")?);
        let cost0_6 = residual(&self.dres0_6, &self.dres1_6, volume(4, "head.volume_1/32")?);
        let (out1_4, out2_4) = {
            let _s = span("head.aggregation_1/8-1/32");
            let out1_4 = self.combine1.forward_t(&cost0_4, &cost0_5, &cost0_6, train);
            let out2_4 = out1_4.apply_t(&self.dres3, train);
            (out1_4, out2_4)
        };

        let s_reg = span("head.regression_1/8");
        let p4 = logits(&self.classif2, &out2_4, train).softmax(1, Kind::Float);
        let values = disparity_values(self.cfg.maxdisp / 8, &p4);
        let pred2_s4 = regress(&p4, &values);
        let mean4 = pred2_s4.detach();
        drop(s_reg);
        let u3 = Uncertainty { gamma: &self.gamma_s3, beta: &self.beta_s3 };
        let samples_s3 = {
            let _s = span("head.sampler_1/4");
            sample(&mean4, &spread(&p4, &values, &mean4), &u3, [h / 4, w / 4], self.cfg.samples_s3, self.cfg.maxdisp, 2)
        };
        let vol3 = {
            let _s = span("head.volume_1/4 (warped)");
            self.warped(fl, fr, 1, &samples_s3, self.cfg.num_groups, hints)?
        };
        let s3 = {
            let _s = span("head.hourglasses_1/4");
            self.s3.forward_t(&self.layout(vol3), train)
        };
        let (pred1_s3, p3) = {
            let _s = span("head.regression_1/4");
            regress_at(&self.s3.classif1, &s3.out2, &samples_s3, train)
        };

        let mean3 = pred1_s3.detach();
        let u2 = Uncertainty { gamma: &self.gamma_s2, beta: &self.beta_s2 };
        let samples_s2 = {
            let _s = span("head.sampler_1/2");
            sample(&mean3, &spread(&p3, &samples_s3, &mean3), &u2, [h / 2, w / 2], self.cfg.samples_s2, self.cfg.maxdisp, 1)
        };
        let vol2 = {
            let _s = span("head.volume_1/2 (warped)");
            self.warped(fl, fr, 0, &samples_s2, self.cfg.num_groups / 2, hints)?
        };
        let s2 = {
            let _s = span("head.hourglasses_1/2");
            self.s2.forward_t(&self.layout(vol2), train)
        };
        let s_reg = span("head.regression_1/2");
        let (pred1_s2, p2) = regress_at(&self.s2.classif1, &s2.out2, &samples_s2, train);
        let spread_s2 = spread(&p2, &samples_s2, &pred1_s2.detach());
        drop(s_reg);
        let _s = span("head.outputs (upsampling)");

        let full = |t: &Tensor, k: f64| (t * k).upsample_bilinear2d(size, true, None, None).squeeze_dim(1);
        let training = maps.then(|| {
            let full_range = |classif: &Classifier, cost: &Tensor| {
                let up = logits(classif, cost, train).unsqueeze(1).upsample_trilinear3d([self.cfg.maxdisp, h, w], true, None, None, None).squeeze_dim(1);
                soft_argmax(&up).squeeze_dim(1)
            };
            let cascade = |classif: &Classifier, cost: &Tensor, samples: &Tensor, k: f64| full(&regress_at(classif, cost, samples, train).0, k);
            vec![
                full_range(&self.classif0, &cost0_4),
                full_range(&self.classif1, &out1_4),
                full(&pred2_s4, 8.0),
                cascade(&self.s3.classif0, &s3.cost0, &samples_s3, 4.0),
                cascade(&self.s3.classifmid, &s3.out1, &samples_s3, 4.0),
                full(&pred1_s3, 4.0),
                cascade(&self.s2.classif0, &s2.cost0, &samples_s2, 2.0),
                cascade(&self.s2.classifmid, &s2.out1, &samples_s2, 2.0),
                full(&pred1_s2, 2.0),
            ]
        });
        Ok(StereoOutput {
            disparity: full(&pred1_s2, 2.0),
            uncertainty: tch::no_grad(|| full(&spread_s2, 2.0)),
            pred1_s3_up: full(&pred1_s3, 4.0),
            pred2_s4: full(&pred2_s4, 8.0),
            training,
        })
    }
}
